"""An independent numpy statement of the elastic pendulum's ODE, for scipy's Radau, and its energy.

Written from the model's equations in Cartesian coordinates (the dynamics module integrates them in polar
ones), so that agreement checks the integrator and the coordinate change, not one formula against itself.
"""

from __future__ import annotations

import numpy as np
from scipy.integrate import solve_ivp

from lvspc_elastic_pendulum.dynamics import ONSET_WIDTH, REST_LENGTH

GRAVITY = 9.81
FORCE_SCALE = 20.0


def _onset(s: float) -> float:
    return min(max(s / ONSET_WIDTH, 0.0), 1.0)


def tension(z: np.ndarray, rho: np.ndarray) -> float:
    """T = k·stretch(s) + c·ṡ·gate(s) of state z (N)."""
    m_end, k, zeta = rho[1], rho[2], rho[3]
    dx, dy = z[1] - z[0], z[2]
    d = np.hypot(dx, dy)
    s = d - REST_LENGTH
    x = _onset(s)
    stretch = ONSET_WIDTH * x**3 * (1 - 0.5 * x) + max(s - ONSET_WIDTH, 0.0)
    rate = (dx * (z[4] - z[3]) + dy * z[5]) / d
    return k * stretch + 2 * zeta * np.sqrt(k * m_end) * rate * x * x * (3 - 2 * x)


def derivative(_t: float, z: np.ndarray, rho: np.ndarray, u: float) -> np.ndarray:
    m_cart, m_end = rho[0], rho[1]
    dx, dy = z[1] - z[0], z[2]
    d = np.hypot(dx, dy)
    pull = tension(z, rho) * np.array([dx, dy]) / d  # on the cart towards the mass, on the mass towards the pivot
    acc = np.array([(FORCE_SCALE * u + pull[0]) / m_cart, -pull[0] / m_end, -pull[1] / m_end - GRAVITY])
    return np.concatenate([z[3:], acc])


def radau(z0: np.ndarray, rho: np.ndarray, times: np.ndarray, u: float = 0.0) -> np.ndarray:
    """States ``[len(times), 6]`` by scipy's Radau IIA (order 5, stiff), tight tolerances."""
    sol = solve_ivp(derivative, (0.0, times[-1]), z0, method="Radau", t_eval=times, args=(rho, u), rtol=1e-9, atol=1e-11)
    assert sol.success, sol.message
    return sol.y.T


def energy(z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Kinetic + gravitational + spring energy (J) of states ``[..., 6]``."""
    m_cart, m_end, k = rho[0], rho[1], rho[2]
    s = np.hypot(z[..., 1] - z[..., 0], z[..., 2]) - REST_LENGTH
    x = np.clip(s / ONSET_WIDTH, 0.0, 1.0)
    beyond = np.maximum(s - ONSET_WIDTH, 0.0)
    spring = ONSET_WIDTH**2 * (x**4 / 4 - x**5 / 10) + 0.5 * beyond**2 + 0.5 * ONSET_WIDTH * beyond
    kinetic = 0.5 * m_cart * z[..., 3] ** 2 + 0.5 * m_end * (z[..., 4] ** 2 + z[..., 5] ** 2)
    return kinetic + m_end * GRAVITY * z[..., 2] + k * spring


def swinging_state(theta: float, rho: np.ndarray, omega: float = 0.0, x_cart: float = 0.0) -> np.ndarray:
    """The mass at angle θ from the downward vertical, the spring at its static stretch, swinging at ω."""
    d = REST_LENGTH + rho[1] * GRAVITY * max(np.cos(theta), 0.0) / rho[2]
    sin, cos = np.sin(theta), np.cos(theta)
    return np.array([x_cart, x_cart + d * sin, -d * cos, 0.0, omega * d * cos, omega * d * sin])
