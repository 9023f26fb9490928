"""States and random actions that cover what the tethered-mass task visits.

Offline data collection rolls these through the core's SymbolicDynamics and renders every state, so the
samplers decide what the CNN ever sees. The tether env's slider is joint-limited to |x| ≤ 1.2 and the camera
sees |x| ≤ 1.6, but 1 s of unbiased random force (20 N on ~1.5 kg) sends a free cart metres away, out of
view: such frames teach the CNN nothing. So the random actions are an Ornstein–Uhlenbeck force (smooth,
random amplitude and correlation per trajectory) plus a weak random PD leash that pulls the cart back
toward a random centre; the leash is closed around this plugin's own dynamics at nominal ρ, and the
returned actions are open-loop, so with other ρ the cart still mostly stays in view.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from lvspc_cartpole.camera import FRONT_VIEW
from lvspc_cartpole.dynamics import PARAMETERS, RAIL_Y, casadi_function

#: Cart travel of the tether env's slider (joint limits).
CART_RANGE = 1.2
#: Pole lengths the data covers: a 1 m tether, shorter when slack, slightly longer when it stretches.
LENGTH_RANGE = (0.7, 1.3)
#: Cart speeds (m/s) and angular speeds (rad/s) of initial states: what swinging a 1 m tether by hand
#: with a 20 N slider reaches in about a second.
CART_SPEED = 1.5
ANGULAR_SPEED = 4.0


def states_from_angles(
    x_cart: np.ndarray, theta: np.ndarray, length: np.ndarray, v_cart: np.ndarray, omega: np.ndarray
) -> np.ndarray:
    """``z [..., 5]`` from cart position, angle from the downward vertical, length and velocities."""
    x_mass = x_cart + length * np.sin(theta)
    y_mass = RAIL_Y - length * np.cos(theta)
    return np.stack([x_cart, x_mass, y_mass, v_cart, omega], axis=-1)


def sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """``count`` states: cart anywhere on the slider's travel, pole at any angle, moderate velocities."""
    return states_from_angles(
        rng.uniform(-CART_RANGE, CART_RANGE, count),
        rng.uniform(-np.pi, np.pi, count),
        rng.uniform(*LENGTH_RANGE, count),
        rng.uniform(-CART_SPEED, CART_SPEED, count),
        rng.uniform(-ANGULAR_SPEED, ANGULAR_SPEED, count),
    )


def sample_visible_states(rng: np.random.Generator, count: int, margin: float = 0.1) -> np.ndarray:
    """Like :func:`sample_states`, redrawn until the mass is inside the camera's view."""
    out = np.empty((0, 5))
    while len(out) < count:
        z = sample_states(rng, 2 * (count - len(out)) + 8)
        out = np.concatenate([out, z[FRONT_VIEW.contains(z[:, 1], z[:, 2], margin)]])
    return out[:count]


@functools.lru_cache(maxsize=8)
def _batched_dynamics(count: int) -> ca.Function:
    return casadi_function().map(count)


def sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial states ``[count, 5]`` (mass in view) and smooth random commands ``[count, steps, 1]`` in [−1, 1]."""
    z0 = sample_visible_states(rng, count)
    # Per-trajectory character of the random force: amplitude, correlation per step, and leash gains.
    sigma = rng.uniform(0.2, 1.0, count)
    corr = rng.uniform(0.5, 0.95, count)
    centre = rng.uniform(-0.8, 0.8, count)
    k_p = rng.uniform(0.3, 1.0, count)
    k_d = rng.uniform(0.1, 0.4, count)
    noise = rng.standard_normal((steps, count))

    f = _batched_dynamics(count)
    rho = np.repeat(np.array([p.nominal for p in PARAMETERS])[:, None], count, axis=1)
    z = z0.T.copy()
    xi = sigma * noise[0]
    u = np.empty((count, steps, 1))
    for t in range(steps):
        if t > 0:
            xi = corr * xi + np.sqrt(1.0 - corr**2) * sigma * noise[t]
        u[:, t, 0] = np.clip(xi - k_p * (z[0] - centre) - k_d * z[3], -1.0, 1.0)
        z = np.asarray(f(z, u[:, t, 0][None, :], rho))
    return z0, u
