"""States and random actions for the elastic pendulum: the cart-pole's samplers, with this model's velocities.

Positions come from the cart-pole's sampling (:mod:`lvspc_cartpole.sampling`: cart anywhere on the slider, the
mass at any angle) with pivot-to-mass distances from slack to slightly stretched; velocities are the cart-pole's
(cart speed, swing rate) plus a radial speed, written as the mass's Cartesian velocity. Rollout inputs go
through the cart-pole's view check, stepped by this model's dynamics at its own parameter box's corners.
"""

from __future__ import annotations

import numpy as np
from lvspc_cartpole import sampling
from lvspc_core.contracts.specs import SimpleModel
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_elastic_pendulum.dynamics import PARAMETERS, REST_LENGTH

#: Pivot-to-mass distances (m) of sampled states: slack down to the cart-pole's shortest pole, and stretched
#: by at most 2 mm: at the stiff corner of the box (1e5 N/m, 0.05 kg) that stores 0.2 J, which an undamped
#: tether turns into a 3 m/s fling; more is thrown out of view (and rejected) at every stiff corner.
DISTANCE_RANGE = (sampling.LENGTH_RANGE[0], REST_LENGTH + 0.002)
#: Radial speeds (m/s) of sampled states: a slack mass falls towards or away from the pivot.
RADIAL_SPEED = 1.0


def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` states ``[count, 6]``: the cart-pole's positions and speeds, a radial speed, as (x, y) velocities."""
    x_cart = rng.uniform(-sampling.CART_RANGE, sampling.CART_RANGE, count)
    theta = rng.uniform(-np.pi, np.pi, count)
    distance = rng.uniform(*DISTANCE_RANGE, count)
    v_cart = rng.uniform(-sampling.CART_SPEED, sampling.CART_SPEED, count)
    omega = rng.uniform(-sampling.ANGULAR_SPEED, sampling.ANGULAR_SPEED, count)
    radial = rng.uniform(-RADIAL_SPEED, RADIAL_SPEED, count)
    positions = sampling.states_from_angles(x_cart, theta, distance, v_cart, omega)[:, :3]
    sin, cos = np.sin(theta), np.cos(theta)
    v_mass_x = v_cart + radial * sin + distance * omega * cos
    v_mass_y = -radial * cos + distance * omega * sin
    return np.concatenate([positions, np.stack([v_cart, v_mass_x, v_mass_y], axis=-1)], axis=-1)


def sample_rollout_inputs(
    model: SimpleModel, rng: np.random.Generator, count: int, steps: int
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lvspc_cartpole.sampling.sample_rollout_inputs` with this model's states, ρ box and dynamics."""
    dynamics = SymbolicDynamics.from_model(model)
    return sampling.sample_rollout_inputs(rng, count, steps, dynamics, sample=sample_states, parameters=PARAMETERS)
