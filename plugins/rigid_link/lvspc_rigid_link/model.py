"""The rigid-link simple model of a rope held at both ends (paper: "treat the rope as if it is a rigid link").

State z = y = [p_L, p_R] (the two gripper positions, world frame: x right, y up), C = I₆; control
u = [Δp_L, Δp_R], the commanded gripper displacements of one 0.1 s step. The rope is taken to be a rigid link
whose length is whatever the grippers' distance is now: the proposed positions p + Δ are projected back onto
that distance, symmetrically about their midpoint. So the midpoint moves by the mean displacement, the link
turns toward the proposed direction, and the length never changes (exactly, up to round-off). There are no
dynamic parameters (ρ is empty), so the runner skips system identification for this model.
"""

from __future__ import annotations

import casadi as ca
import numpy as np

from lvspc_core.contracts.specs import SimpleModel

DT = 0.1
#: Largest gripper displacement per step (m) — the same bound as the rope env's actions (0.3 m/s).
MAX_STEP = 0.03
#: Regulariser inside the square roots, so a degenerate zero-length link gives finite values and gradients;
#: (1e-9)² is far below float64 round-off at link lengths of centimetres.
EPS = 1e-9

STATE_NAMES = ("left_x", "left_y", "left_z", "right_x", "right_y", "right_z")
CONTROL_NAMES = ("d_left_x", "d_left_y", "d_left_z", "d_right_x", "d_right_y", "d_right_z")

#: Where sampled links lie: around the rope task's workspace (its layout numbers, copied: a link over and in
#: the gap between the obstacles, roughly along x, 0.40–0.50 m long like the 0.5 m rope held nearly taut).
CENTRE_LOWER = np.array([-0.10, 0.06, -0.12])
CENTRE_UPPER = np.array([0.10, 0.42, 0.32])
LENGTH_RANGE = (0.40, 0.50)
YAW_RANGE = 0.35  # rad about the vertical
PITCH_RANGE = 0.25  # rad out of the horizontal


def rigid_link_dynamics(z: ca.SX, u: ca.SX, rho: ca.SX) -> ca.SX:
    """z' = project(z + u) onto |p_R' − p_L'| = |p_R − p_L|, symmetric about the proposed midpoint."""
    del rho  # no parameters
    p_left, p_right = z[0:3], z[3:6]
    length = ca.sqrt(ca.sumsqr(p_right - p_left) + EPS**2)
    q_left, q_right = p_left + u[0:3], p_right + u[3:6]
    mid = 0.5 * (q_left + q_right)
    span = q_right - q_left
    scale = 0.5 * length / ca.sqrt(ca.sumsqr(span) + EPS**2)
    return ca.vertcat(mid - scale * span, mid + scale * span)


def link_endpoints(centre: np.ndarray, length: np.ndarray, yaw: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    """States ``[B, 6]`` of links with the given centres, lengths and directions (yaw about y, pitch up)."""
    direction = np.stack([np.cos(pitch) * np.cos(yaw), np.sin(pitch), -np.cos(pitch) * np.sin(yaw)], axis=-1)
    half = 0.5 * np.asarray(length)[..., None] * direction
    return np.concatenate([centre - half, centre + half], axis=-1)


def sample_links(
    rng: np.random.Generator, count: int, length_range: tuple[float, float], scale: float = 1.0
) -> np.ndarray:
    """States ``[count, 6]`` of segments over the rope task's workspace: uniform centres and directions, lengths
    ``scale`` × U(``length_range``). Any model whose state is the two rope ends samples through it."""
    centre = rng.uniform(CENTRE_LOWER, CENTRE_UPPER, size=(count, 3))
    length = scale * rng.uniform(*length_range, size=count)
    yaw = rng.uniform(-YAW_RANGE, YAW_RANGE, size=count)
    pitch = rng.uniform(-PITCH_RANGE, PITCH_RANGE, size=count)
    return link_endpoints(centre, length, yaw, pitch)


def random_displacements(rng: np.random.Generator, count: int, steps: int) -> np.ndarray:
    """I.i.d. uniform gripper displacements ``[count, steps, 6]`` within the env's bound (random actions)."""
    return rng.uniform(-MAX_STEP, MAX_STEP, size=(count, steps, 6))


def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    return sample_links(rng, count, LENGTH_RANGE)


def sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial links spread over the workspace and random actions."""
    z0 = sample_states(rng, count)
    return z0, random_displacements(rng, count, steps)


RIGID_LINK_MODEL = SimpleModel(
    name="rigid_link",
    state_names=STATE_NAMES,
    observation_dim=6,
    control_names=CONTROL_NAMES,
    control_lower=(-MAX_STEP,) * 6,
    control_upper=(MAX_STEP,) * 6,
    parameters=(),
    dt=DT,
    dynamics=rigid_link_dynamics,
    sample_states=sample_states,
    sample_rollout_inputs=sample_rollout_inputs,
    description="a rope held at both ends, treated as a rigid link of fixed length (no parameters)",
)
