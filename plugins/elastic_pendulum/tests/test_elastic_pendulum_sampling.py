"""The samplers: the cart-pole's positions with this model's velocities, and rollouts that stay in view."""

from __future__ import annotations

import numpy as np
import torch
from lvspc_cartpole import sampling as cartpole_sampling
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_elastic_pendulum.dynamics import PARAMETERS
from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL
from lvspc_elastic_pendulum.sampling import DISTANCE_RANGE, RADIAL_SPEED, sample_states


def test_states_span_slack_to_slightly_stretched_with_the_cart_poles_speeds() -> None:
    z = sample_states(np.random.default_rng(0), 4000)
    offset = z[:, 1:3] - np.stack([z[:, 0], np.zeros(len(z))], -1)
    d = np.hypot(*offset.T)
    assert DISTANCE_RANGE[0] <= d.min() and d.max() <= DISTANCE_RANGE[1]
    assert (d < 1.0).mean() > 0.9 and (d > 1.0).any()
    unit = offset / d[:, None]
    relative = z[:, 4:6] - np.stack([z[:, 3], np.zeros(len(z))], -1)
    radial = (relative * unit).sum(-1)
    swing = (relative[:, 0] * -unit[:, 1] + relative[:, 1] * unit[:, 0]) / d  # θ̇ about the pivot
    assert np.abs(radial).max() <= RADIAL_SPEED and np.abs(swing).max() <= cartpole_sampling.ANGULAR_SPEED
    assert np.abs(z[:, 3]).max() <= cartpole_sampling.CART_SPEED


def test_rollout_inputs_keep_cart_and_mass_in_view_at_every_corner_of_the_box() -> None:
    z0, u = ELASTIC_PENDULUM_MODEL.sample_rollout_inputs(np.random.default_rng(0), 40, 20)
    assert z0.shape == (40, 6) and u.shape == (40, 20, 1) and np.abs(u).max() <= 1.0
    dyn = SymbolicDynamics.from_model(ELASTIC_PENDULUM_MODEL)
    rho = torch.as_tensor(cartpole_sampling.check_parameters(PARAMETERS))[:, None, :]  # [17, 1, 4]
    with torch.no_grad():
        states = dyn.rollout(torch.as_tensor(z0)[None], torch.as_tensor(u)[None], rho).numpy()  # [17, 40, 21, 6]
    assert cartpole_sampling.frames_in_view(states[:, :, :-1]).all()
