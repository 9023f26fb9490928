"""``tether_heavy``: the tethered mass with the end mass and the slider both twice as heavy.

Why these two and this factor: the cart-pole's nominal ρ describes the 1 kg slider and the 0.5 kg mass, and a
test of system identification needs a rig it describes clearly wrongly. Doubling both halves the cart's
response to the same 20 N command while every pendulum term (m_p/(m_c + m_p s²), gravity, swing frequency)
stays nearly as it was, since the chain (0.1 kg, unchanged) is a small share of either: the nominal model
overestimates the control authority by 2×, a gross error that one look at a push shows, in the two parameters
the data determines best. Doubled, the parameters stay inside the cart-pole's box (mass_pole ≤ 1.5 kg), so
sysid can reach them. Images are the tether env's (same sizes and colours), so its perception is reused.

The true-equivalent cart-pole ρ: the translational mass must total slider + chain + mass = 3.1 kg; a point
mass at the tether's end that carries the chain's pendulum terms takes between a third (its inertia about the
pivot) and a half (its gravity torque) of the chain, so mass_pole ≈ 1.03–1.05 kg, mass_cart ≈ 2.05–2.07 kg,
and angular_damping ≈ 0 (hinge damping 0.002 N·m·s/rad per joint). For the plain tether the same rule gives
mass_cart 1.05–1.07, mass_pole 0.53–0.55, where its runs' sysid landed (docs/results/tether.md).
"""

from __future__ import annotations

import mujoco

from lvspc_tether import geometry as g
from lvspc_tether import mjcf
from lvspc_tether.env import TetherEnv

#: Body → factor on its mass and inertia (the chain links keep theirs).
MASS_FACTORS: dict[str, float] = {mjcf.CART_BODY: 2.0, mjcf.MASS_BODY: 2.0}
#: The cart-pole ρ = (mass_cart, mass_pole, angular_damping) equivalent to this rig (see the module docstring).
TRUE_EQUIVALENT_RHO = (2.06, 1.04, 0.0)


def heavy_model(timestep: float = g.TIMESTEP) -> mujoco.MjModel:
    """The tether model with MASS_FACTORS applied (mass and inertia scale together: the same shapes, denser)."""
    model = mjcf.build_model(timestep)
    for body, factor in MASS_FACTORS.items():
        index = model.body(body).id
        model.body_mass[index] *= factor
        model.body_inertia[index] *= factor
    mujoco.mj_setConst(model, mujoco.MjData(model))
    return model


class HeavyTetherEnv(TetherEnv):
    """:class:`TetherEnv` on :func:`heavy_model`; tasks, events, images and costs are the tether env's."""

    def build_model(self, timestep: float) -> mujoco.MjModel:
        return heavy_model(timestep)
