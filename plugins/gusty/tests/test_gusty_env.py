"""The gusty cart-pole against its own definition: the simple model's dynamics outside the band, a gust inside."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lvspc_cartpole import CARTPOLE_MODEL, FLOAT_KEYS, AppearanceRanges
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_gusty import dynamics, tasks
from lvspc_gusty import geometry as g
from lvspc_gusty.env import APPEARANCE, GustyEnv

#: A start with the hanging mass inside the band, and one far left of it (the target is the same).
IN_BAND = {"goal": [0.45, -0.4], "radius": 0.12, "cart_x": 0.0}
CLEAR = {"goal": [0.45, -0.4], "radius": 0.12, "cart_x": -1.0}


def _simple_model_step(z: np.ndarray, u: float) -> np.ndarray:
    dyn = SymbolicDynamics.from_model(CARTPOLE_MODEL)
    rho = torch.as_tensor(CARTPOLE_MODEL.nominal_parameters, dtype=torch.float64)
    out = dyn(torch.as_tensor(z[None]), torch.tensor([[u]], dtype=torch.float64), rho[None])
    return out[0].numpy()


@pytest.fixture
def env():
    e = GustyEnv()
    yield e
    e.close()


@pytest.mark.parametrize("u", [0.0, 0.7])
def test_outside_the_band_a_step_is_the_simple_model_at_nominal_rho(env: GustyEnv, u: float) -> None:
    _, info = env.reset(seed=3, options={"task": CLEAR})
    for _ in range(3):
        z = info["true_state"]
        info = env.step([u])[4]
        assert not info["events"]["in_gust"]
        # 20 substeps against the model's 4: the same RK4 flow, up to its truncation error
        assert np.allclose(info["true_state"], _simple_model_step(z, u), atol=1e-6)


def test_inside_the_band_the_gust_pushes_the_mass_right(env: GustyEnv) -> None:
    _, info = env.reset(seed=3, options={"task": IN_BAND})
    z = info["true_state"]
    assert info["events"]["in_gust"] and dynamics.in_band(z[1], z[2])
    info = env.step([0.0])[4]
    error = info["true_state"] - _simple_model_step(z, 0.0)
    assert info["events"]["in_gust"]
    # a hanging mass: F/m_p = 24 m/s² along the swing, ½·24·0.05² = 3 cm of mass travel, 1.2 rad/s of swing
    assert error[1] == pytest.approx(0.5 * g.GUST_FORCE / dynamics.MASS_POLE * 0.05**2, rel=0.1)
    assert error[4] == pytest.approx(g.GUST_FORCE / dynamics.MASS_POLE * 0.05, rel=0.1)
    assert abs(error[0]) < 2e-3  # the cart hardly feels a push at right angles to a hanging pole


def test_without_the_gust_the_band_is_the_simple_model_too() -> None:
    calm = GustyEnv(gust_force=0.0)
    _, info = calm.reset(seed=3, options={"task": IN_BAND})
    z = info["true_state"]
    info = calm.step([0.0])[4]
    assert info["events"]["in_gust"] and calm.band["force"] == 0.0
    assert np.allclose(info["true_state"], _simple_model_step(z, 0.0), atol=1e-6)


def test_the_kick_is_the_impulse_through_the_cart_poles_mass_matrix() -> None:
    """Against M(θ) Δq̇ = (J, J L cos θ), solved numerically, at a tilted pole."""
    length, theta, impulse = 0.9, 0.6, 0.3
    z = np.array([0.2, 0.2 + length * np.sin(theta), -length * np.cos(theta), 0.5, -1.0])
    m_c, m_p = dynamics.MASS_CART, dynamics.MASS_POLE
    c = np.cos(theta)
    mass_matrix = np.array([[m_c + m_p, m_p * length * c], [m_p * length * c, m_p * length**2]])
    expected = np.linalg.solve(mass_matrix, [impulse, impulse * length * c])
    kicked = dynamics.kick(z, impulse)
    assert np.allclose(kicked[3:] - z[3:], expected, rtol=1e-12)
    assert np.array_equal(kicked[:3], z[:3])


def test_in_band_is_the_documented_rectangle() -> None:
    x0, x1 = g.BAND_X
    y0, y1 = g.BAND_Y
    xs = np.array([x0 - 1e-9, x0, 0.5 * (x0 + x1), x1, x1 + 1e-9])
    assert dynamics.in_band(xs, 0.5 * (y0 + y1)).tolist() == [False, True, True, True, False]
    assert dynamics.in_band(0.5 * (x0 + x1), np.array([y0 - 1e-9, y1 + 1e-9])).tolist() == [False, False]


def test_the_test_tasks_put_the_band_between_the_start_and_the_target() -> None:
    for task in tasks.test_tasks():
        assert task["cart_x"] < g.BAND_X[0] and g.BAND_X[1] < task["goal"][0]
        assert task["goal"][1] - task["radius"] > g.BAND_Y[1]  # the target itself is above the band


def test_the_appearance_is_one_draw_inside_the_renderers_randomisation() -> None:
    ranges = AppearanceRanges()
    bounds = {
        "background": ranges.background,
        "gradient_x": ranges.gradient,
        "gradient_y": ranges.gradient,
        "rail_intensity": ranges.rail_intensity,
        "rail_half_width": ranges.rail_half_width,
        "cart_half_width": ranges.cart_half_width,
        "cart_half_height": ranges.cart_half_height,
        "cart_intensity": ranges.cart_intensity,
        "pole_radius": (ranges.pole_radius[0], ranges.pole_to_mass_radius * float(APPEARANCE["mass_radius"][0])),
        "pole_bend": (0.0, 0.0),
        "pole_intensity": ranges.pole_intensity,
        "mass_radius": ranges.mass_radius,
        "mass_intensity": ranges.mass_intensity,
        "noise_std": ranges.noise_std,
    }
    assert set(bounds) == set(FLOAT_KEYS)
    for key, (lo, hi) in bounds.items():
        assert lo <= float(APPEARANCE[key][0]) <= hi, key
    target = ("distractor_half_width", "distractor_intensity")
    assert ranges.distractor_radius[0] <= APPEARANCE[target[0]][0, 0] <= ranges.distractor_radius[1]
    assert ranges.distractor_intensity[0] <= APPEARANCE[target[1]][0, 0] <= ranges.distractor_intensity[1]


def test_the_target_is_drawn_where_the_task_puts_it(env: GustyEnv) -> None:
    """The first distractor disk is the target: the frame differs from the same state without it only there."""
    obs, info = env.reset(seed=0, options={"task": CLEAR})
    bare = {k: v.copy() for k, v in APPEARANCE.items()}
    bare["distractor_visible"][0, 0] = 0.0
    plain = env._renderer.render(info["true_state"][None], bare)[0]
    rows, cols = np.nonzero(np.abs(obs - plain)[0] > 0.05)
    view = env._renderer.view
    x, y = view.column_centres()[cols], view.row_centres()[rows]
    assert len(rows) > 0
    assert np.all(np.hypot(x - CLEAR["goal"][0], y - CLEAR["goal"][1]) < CLEAR["radius"] + view.pixel_size)


def test_the_pairing_reuses_the_cartpole_front_renderer() -> None:
    pairing = load_plugins().pairing("cartpole", "cartpole_gusty")
    assert pairing.renderer.name == "cartpole_front"
