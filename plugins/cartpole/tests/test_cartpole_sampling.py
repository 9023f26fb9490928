"""The samplers cover what the tether task visits, and their random actions keep the cart in view."""

from __future__ import annotations

import numpy as np
import torch

from lvspc_core.symbolic import SymbolicDynamics

from lvspc_cartpole.camera import FRONT_VIEW
from lvspc_cartpole.model import CARTPOLE_MODEL
from lvspc_cartpole.sampling import CART_RANGE, LENGTH_RANGE, sample_rollout_inputs, sample_states


def angles_and_lengths(z: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    dx, dy = z[:, 1] - z[:, 0], z[:, 2]
    return np.arctan2(dx, -dy), np.hypot(dx, dy)


def test_states_cover_the_slider_all_angles_and_lengths() -> None:
    z = sample_states(np.random.default_rng(0), 4000)
    theta, length = angles_and_lengths(z)
    assert z[:, 0].min() < -0.95 * CART_RANGE and z[:, 0].max() > 0.95 * CART_RANGE
    assert np.all(np.abs(z[:, 0]) <= CART_RANGE)
    counts, _ = np.histogram(theta, bins=8, range=(-np.pi, np.pi))
    assert counts.min() > 0.8 * len(z) / 8, f"angles are not covered evenly: {counts}"
    assert length.min() >= LENGTH_RANGE[0] - 1e-12 and length.max() <= LENGTH_RANGE[1] + 1e-12
    assert length.min() < LENGTH_RANGE[0] + 0.02 and length.max() > LENGTH_RANGE[1] - 0.02


def test_rollout_inputs_are_smooth_bounded_commands_from_visible_states() -> None:
    z0, u = sample_rollout_inputs(np.random.default_rng(1), 500, 20)
    assert z0.shape == (500, 5) and u.shape == (500, 20, 1)
    assert np.all(FRONT_VIEW.contains(z0[:, 1], z0[:, 2]))
    assert np.all(np.abs(u) <= 1.0)
    # Smooth: consecutive commands are strongly correlated (white noise would give ~0), yet they vary.
    a, b = u[:, :-1, 0].ravel(), u[:, 1:, 0].ravel()
    assert np.corrcoef(a, b)[0, 1] > 0.5
    assert u.std() > 0.3


def test_rollouts_mostly_stay_in_view() -> None:
    """At nominal ρ, and with ρ drawn uniformly in its box per trajectory (what offline collection does)."""
    dyn = SymbolicDynamics.from_model(CARTPOLE_MODEL)
    rng = np.random.default_rng(2)
    z0, u = sample_rollout_inputs(rng, 1000, 20)
    lo, hi = CARTPOLE_MODEL.parameter_bounds
    for rho in (CARTPOLE_MODEL.nominal_parameters, rng.uniform(lo, hi, (1000, 3))):
        with torch.no_grad():
            traj = dyn.rollout(torch.as_tensor(z0), torch.as_tensor(u), torch.as_tensor(rho)).numpy()
        cart_visible = FRONT_VIEW.contains(traj[..., 0], np.zeros_like(traj[..., 0]))
        visible = FRONT_VIEW.contains(traj[..., 1], traj[..., 2]) & cart_visible
        assert visible.mean() > 0.85, f"only {visible.mean():.0%} of rollout frames are in view"
