"""The true system of ``cartpole_gusty``: the ``cartpole`` simple model's own dynamics plus a regional gust.

Without the gust this is exactly :func:`lvspc_cartpole.cartpole_dynamics` at the nominal ρ, only
integrated more finely (``SUBSTEPS`` split-RK4 substeps per control period instead of the model's 4), so the
simple model is right everywhere but in the gust band. The gust is a horizontal force ``GUST_FORCE`` on the
pole's mass while the mass centre is inside the band (:func:`in_band`), added by Strang splitting: half a kick
at the start of each substep, the cart-pole substep, half a kick at its end, each kick the exact velocity
change of the impulse on the cart-pole's mass matrix.

The kick: with q = (x_cart, θ), a horizontal force F on the mass at ``(x_cart + L sin θ, −L cos θ)`` is the
generalised force ``(F, F L cos θ)``; through the inverse mass matrix of a point mass m_p on a cart m_c, an
impulse J = F·h changes the velocities by ``Δẋ = J s² / (m_c + m_p s²)`` and
``Δθ̇ = J c m_c / (L m_p (m_c + m_p s²))`` (s = sin θ, c = cos θ), the positions not at all.
"""

from __future__ import annotations

import functools

import casadi as ca
import numpy as np

from lvspc_cartpole import CARTPOLE_MODEL, DT, RAIL_Y, cartpole_dynamics

from lvspc_gusty import geometry as g

#: ρ of the true system: the simple model's nominal parameters (so sysid has nothing to correct).
TRUE_RHO = CARTPOLE_MODEL.nominal_parameters.copy()
MASS_CART, MASS_POLE = float(TRUE_RHO[0]), float(TRUE_RHO[1])
#: Split-RK4 substeps per control period (the simple model uses 4; its energy drift is ~1e-6 over 10 s there).
SUBSTEPS = 20
SUBSTEP = DT / SUBSTEPS


@functools.cache
def _substep() -> ca.Function:
    """One cart-pole substep of length SUBSTEP at the true ρ, without the gust: (z[5], u[1]) → z[5]."""
    z, u = ca.SX.sym("z", 5), ca.SX.sym("u", 1)
    nxt = cartpole_dynamics(z, u, ca.DM(TRUE_RHO), substeps=1, dt=SUBSTEP)
    return ca.Function("gusty_substep", [z, u], [nxt])


def in_band(x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
    """Whether mass centres at world (x, y) are inside the gust band (a rectangle, edges included)."""
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    return (x >= g.BAND_X[0]) & (x <= g.BAND_X[1]) & (y >= g.BAND_Y[0]) & (y <= g.BAND_Y[1])


def kick(z: np.ndarray, impulse: float) -> np.ndarray:
    """The state after a horizontal impulse ``impulse`` (N·s) on the mass of cart-pole state ``z [5]``."""
    dx, dy = z[1] - z[0], z[2] - RAIL_Y
    length = float(np.hypot(dx, dy))
    s, c = dx / length, -dy / length
    inertia = MASS_CART + MASS_POLE * s * s
    out = np.array(z, dtype=float, copy=True)
    out[3] += impulse * s * s / inertia
    out[4] += impulse * c * MASS_CART / (length * MASS_POLE * inertia)
    return out


def gust_impulse(z: np.ndarray, duration: float, force: float = g.GUST_FORCE) -> float:
    """The gust's impulse on the mass of ``z`` over ``duration`` s: ``force·duration`` inside the band, else 0."""
    return force * duration if bool(in_band(z[1], z[2])) else 0.0


def substep(z: np.ndarray, u: float, force: float = g.GUST_FORCE) -> np.ndarray:
    """One SUBSTEP of the true system from ``z [5]`` under the normalised command u (``force=0``: no gust)."""
    z = kick(z, gust_impulse(z, 0.5 * SUBSTEP, force))
    z = np.asarray(_substep()(z, u), dtype=float).reshape(5)
    return kick(z, gust_impulse(z, 0.5 * SUBSTEP, force))
