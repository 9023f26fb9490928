"""The two-free-ends simple model of a rope held at both ends: each end follows its gripper.

State z = y = [p_L, p_R] (the two rope ends, world frame: x right, y up), C = I₆, as the rigid link's, so the
two models' likelihoods compare like for like; control u = [Δp_L, Δp_R], the commanded gripper displacements
of one 0.1 s step, within the rigid link's bound. z' = z + u while the ends stay within the rope's length of
each other. Commanded farther apart, the ends are pulled in symmetrically about their midpoint to the rope's
length: the rope cannot stretch, and that is exactly what the rope env does with its gripper targets
(``lvspc_rope.geometry.MAX_GRIPPER_DISTANCE``), so the model predicts the grippers where the env puts them.
There are no dynamic parameters (ρ is empty), so the runner skips system identification for this model.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np

from lvspc_rigid_link.model import EPS, RIGID_LINK_MODEL, random_displacements, sample_links
from lvspc_rope.geometry import MAX_GRIPPER_DISTANCE, ROPE_LENGTH

#: Distance between the sampled ends, as fractions of the rope's length: from well slack to taut.
SPAN_RANGE = (0.5, 1.0)


def free_ends_dynamics(z: ca.SX, u: ca.SX, rho: ca.SX) -> ca.SX:
    """z' = z + u, pulled in symmetrically about the midpoint to ``MAX_GRIPPER_DISTANCE`` where it is longer."""
    del rho  # no parameters
    q_left, q_right = z[0:3] + u[0:3], z[3:6] + u[3:6]
    mid = 0.5 * (q_left + q_right)
    span = q_right - q_left
    distance = ca.sqrt(ca.sumsqr(span) + EPS**2)  # EPS: finite values and gradients in the unused branch
    half = 0.5 * MAX_GRIPPER_DISTANCE / distance * span
    return ca.if_else(distance > MAX_GRIPPER_DISTANCE, ca.vertcat(mid - half, mid + half), ca.vertcat(q_left, q_right))


def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """Ends placed as the rigid link places its links (centre, yaw, pitch), ``SPAN_RANGE`` of the rope apart."""
    return sample_links(rng, count, SPAN_RANGE, scale=ROPE_LENGTH)


def sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial ends spread over the workspace and random actions."""
    z0 = sample_states(rng, count)
    return z0, random_displacements(rng, count, steps)


#: The rigid link's state, observation and controls, with other dynamics and sampling.
FREE_ENDS_MODEL = dataclasses.replace(
    RIGID_LINK_MODEL,
    name="free_ends",
    dynamics=free_ends_dynamics,
    sample_states=sample_states,
    sample_rollout_inputs=sample_rollout_inputs,
    description="a rope held at both ends, each end following its gripper, never farther apart than the rope's length (no parameters)",
)
