"""The samplers cover what the tether task visits, and their rollouts keep cart and mass in view."""

from __future__ import annotations

import numpy as np
import torch

from lvspc_core.symbolic import SymbolicDynamics

from lvspc_cartpole.camera import FRONT_VIEW
from lvspc_cartpole.model import CARTPOLE_MODEL
from lvspc_cartpole.sampling import (
    CART_RANGE,
    LENGTH_RANGE,
    MASS_MARGIN,
    sample_states,
)

#: What offline data collection calls: the sampler with its view check stepped by the model's own dynamics.
sample_rollout_inputs = CARTPOLE_MODEL.sample_rollout_inputs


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
    assert np.all(FRONT_VIEW.contains(z0[:, 1], z0[:, 2], MASS_MARGIN))
    assert np.all(np.abs(u) <= 1.0)
    # Smooth: consecutive commands are strongly correlated (white noise would give ~0), yet they vary.
    a, b = u[:, :-1, 0].ravel(), u[:, 1:, 0].ravel()
    assert np.corrcoef(a, b)[0, 1] > 0.5
    assert u.std() > 0.03


def collected_frames(seed: int, trajectories: int, steps: int = 20) -> tuple[np.ndarray, np.ndarray]:
    """States ``[trajectories, steps, 5]`` as ``collect_dataset`` makes them with random ρ (sampler, then ρ
    uniform in the box from the same rng, rolled out over the first ``steps − 1`` actions), and that ρ."""
    rng = np.random.default_rng(seed)
    z0, u = sample_rollout_inputs(rng, trajectories, steps)
    lo, hi = CARTPOLE_MODEL.parameter_bounds
    rho = rng.uniform(lo, hi, (trajectories, CARTPOLE_MODEL.parameter_dim))
    dyn = SymbolicDynamics.from_model(CARTPOLE_MODEL)
    with torch.no_grad():
        states = dyn.rollout(torch.from_numpy(z0), torch.from_numpy(u[:, : steps - 1]), torch.from_numpy(rho))
    return states.numpy(), rho


def out_of_view(states: np.ndarray) -> np.ndarray:
    """Frames whose cart or mass centre is outside the camera's view."""
    cart = FRONT_VIEW.contains(states[..., 0], np.zeros_like(states[..., 0]))
    return ~(cart & FRONT_VIEW.contains(states[..., 1], states[..., 2]))


def test_rollouts_stay_in_view_under_random_rho() -> None:
    """Out-of-view frames made ~7% of the data (and the CNN's RMSE 9% of the width); the goal is < 0.5%."""
    states, rho = collected_frames(seed=3, trajectories=400)
    assert rho[:, 0].min() < 0.5, "the draw should reach the light carts that drift furthest"
    fraction = out_of_view(states).mean()
    assert fraction < 0.005, f"{fraction:.2%} of collected frames have the cart or mass out of view"


def test_rollouts_still_cover_what_the_tether_task_visits() -> None:
    states, _ = collected_frames(seed=4, trajectories=400)
    frames = states.reshape(-1, 5)
    theta, length = angles_and_lengths(frames)
    x_cart = frames[:, 0]
    assert np.percentile(x_cart, 1) < -0.9 and np.percentile(x_cart, 99) > 0.9
    assert x_cart.std() > 0.4
    counts, _ = np.histogram(theta, bins=8, range=(-np.pi, np.pi))
    assert counts.min() > 0.04 * len(frames), f"some angles are hardly seen: {counts}"
    assert length.min() < LENGTH_RANGE[0] + 0.02 and length.max() > LENGTH_RANGE[1] - 0.02
    assert np.percentile(np.abs(frames[:, 3]), 99) > 1.5  # m/s
    assert np.percentile(np.abs(frames[:, 4]), 99) > 4.0  # rad/s


def test_long_horizons_still_fill_the_batch() -> None:
    """Past ~2 s hardly any candidate stays in view at every ρ; the longest-in-view ones fill the batch."""
    z0, u = sample_rollout_inputs(np.random.default_rng(5), 6, 60)
    assert z0.shape == (6, 5) and u.shape == (6, 60, 1)
    assert np.all(np.isfinite(z0)) and np.all(np.abs(u) <= 1.0)
