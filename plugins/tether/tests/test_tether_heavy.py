"""``tether_heavy`` against the plain tether env: the same rig with the mass and the slider twice as heavy."""

from __future__ import annotations

import numpy as np
import pytest

from lvspc_tether import geometry as g
from lvspc_tether.env import TetherEnv
from lvspc_tether.heavy import HeavyTetherEnv

#: Out of reach (above the rail), so a push runs without events.
FAR = {"goal": [0.0, 1.5], "radius": g.TARGET_RADIUS}


def _push(env: TetherEnv, steps: int) -> float:
    """Cart displacement after ``steps`` control periods of full force from rest, mass hanging straight."""
    env.reset(seed=0, options={"task": FAR, "init_cart_x": 0.0})
    env.data.qpos[1:] = 0.0
    for _ in range(steps):
        info = env.step([1.0])[4]
    return float(info["cart_position"][0])


def test_the_mass_and_the_slider_weigh_twice_as_much_and_the_chain_the_same() -> None:
    plain, heavy = TetherEnv(), HeavyTetherEnv()
    try:
        ratio = heavy.model.body_mass / plain.model.body_mass.clip(min=1e-12)
        cart, mass = plain.model.body("cart").id, plain.model.body("mass").id
        assert ratio[cart] == pytest.approx(2.0) and ratio[mass] == pytest.approx(2.0)
        links = [plain.model.body(f"link{i}").id for i in range(g.N_LINKS)]
        assert np.allclose(ratio[links], 1.0)
        moving = heavy.model.body_subtreemass[cart]  # recomputed by mj_setConst: slider + chain + mass
        assert moving == pytest.approx(2 * g.SLIDER_MASS + g.TETHER_MASS + 2 * g.MASS)
    finally:
        plain.close()
        heavy.close()


def test_the_same_push_moves_the_heavy_cart_half_as_far() -> None:
    """From rest with the mass hanging, F accelerates the slider (and the chain's top) before the tilting tether
    pulls back, so x lies between F t²/(2 M_total) and F t²/(2 M_slider); twice both masses, half the way."""
    plain, heavy = TetherEnv(), HeavyTetherEnv()
    try:
        x_plain, x_heavy = _push(plain, 3), _push(heavy, 3)
    finally:
        plain.close()
        heavy.close()
    t = 3 * g.CONTROL_DT
    reach = g.FORCE_GEAR * t**2 / 2
    assert reach / (g.SLIDER_MASS + g.TETHER_MASS + g.MASS) < x_plain < reach / g.SLIDER_MASS
    assert x_heavy / x_plain == pytest.approx(0.5, rel=0.05)
