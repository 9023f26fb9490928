"""The task cost and c_env on hand-built trajectories whose every term is known in closed form."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.control.cost import PlanningCost, goal_memory
from lvspc_tether import geometry as g
from lvspc_tether import shapes, tasks
from lvspc_tether.cost import POSITION_ENTRIES, CartpoleTetherCost, PaperTetherCost, env_cost
from lvspc_tether.env import TetherEnv

TASK = {"goal": [0.3, -0.5], "radius": g.TARGET_RADIUS}
F64 = torch.float64


def _cost(task=TASK, dtype=F64) -> CartpoleTetherCost:
    return CartpoleTetherCost.from_task(task, "cpu", dtype)


def _terms(
    cost: CartpoleTetherCost, z: torch.Tensor, sigma: torch.Tensor | None = None, beta: float = 0.0, entries=POSITION_ENTRIES
) -> dict[str, torch.Tensor]:
    """The per-step terms under the core's rule, with the σ entries the registered cost declares."""
    sigma = torch.zeros_like(z) if sigma is None else sigma
    return PlanningCost(cost, entries).terms(z, sigma, torch.zeros(*z.shape[:-1], 1, dtype=z.dtype), beta)


def _state(cart_x: float, mass: tuple[float, float]) -> list[float]:
    return [cart_x, mass[0], mass[1], 0.0, 0.0]


AWAY = _state(-0.5, (-0.5, -1.0))  # hanging, far from the goal, pole clear of the target
TOUCH = _state(0.3, (0.3, -1.0))  # hanging straight through the target


def test_goal_memory_is_exclusive_and_switches_off_every_task_term() -> None:
    """δ_g[t] = 0 iff the goal was reached at some t' < t: the reaching step still pays its distance."""
    cost = _cost()
    goal = cost.goal_state()
    z = torch.tensor([AWAY, AWAY, goal.tolist(), AWAY, TOUCH, AWAY], dtype=F64)[None]
    terms = _terms(cost, z, beta=0.0)
    assert goal_memory(cost.reached(z), F64)[0].tolist() == [1, 1, 1, 0, 0, 0]
    d_away = float(np.hypot(-0.5 - 0.3, -1.0 + 0.5))
    d_goal = float(torch.linalg.vector_norm(goal[1:3] - torch.tensor(TASK["goal"], dtype=F64)))
    assert torch.allclose(terms["distance"][0], torch.tensor([d_away, d_away, d_goal, 0, 0, 0], dtype=F64))
    assert 0 < d_goal < g.GOAL_TOLERANCE
    assert terms["collision"].abs().sum() == 0  # the touch at t=4 comes after the goal: the episode was over
    assert terms["off_screen"].abs().sum() == 0


def test_a_touch_costs_ten_at_every_later_step() -> None:
    cost = _cost()
    z = torch.tensor([AWAY, TOUCH, AWAY, AWAY], dtype=F64)[None]
    terms = _terms(cost, z, beta=1.0)
    assert cost.collides(z)[0].tolist() == [False, True, False, False]
    assert terms["collision"][0].tolist() == [0.0, 10.0, 10.0, 10.0]


@pytest.mark.parametrize("margin", [0.0, 0.05, g.COLLISION_MARGIN])
def test_the_pole_counts_as_touching_within_the_margin_and_the_env_test_does_not(margin: float) -> None:
    """A pole passing beside the target: a touch for the task cost iff within radius + tether radius + margin."""
    cost = CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, margin)
    assert _cost().margin == g.COLLISION_MARGIN  # the registered cost uses the documented margin
    gx, gy = TASK["goal"]
    reach = g.TARGET_RADIUS + g.TETHER_RADIUS + margin
    inside, outside = gx - reach + 0.005, gx - reach - 0.005  # a vertical pole hanging beside the target
    z = torch.tensor([_state(inside, (inside, gy - 0.5)), _state(outside, (outside, gy - 0.5))], dtype=F64)
    assert cost.collides(z).tolist() == [True, False]
    pole = np.array([[inside, g.RAIL_Y], [inside, gy - 0.5]])
    assert bool(shapes.tether_hits_target(pole, np.array([gx, gy]))) == (margin < 0.005)


def test_a_margin_that_leaves_no_reachable_goal_is_refused() -> None:
    with pytest.raises(ValueError, match="collision margin"):
        CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, 2 * g.MASS_RADIUS)


def test_the_cart_box_touching_a_target_on_the_rail_counts() -> None:
    cost = _cost({"goal": [0.5, 0.0]})
    edge = 0.5 - g.CART_HALF_SIZE[0] - g.TARGET_RADIUS
    z = torch.tensor([_state(edge - 0.01, (edge - 0.01, -1.0)), _state(edge + 0.01, (edge + 0.01, -1.0))], dtype=F64)
    assert cost.collides(z).tolist() == [False, True]


def test_off_screen_counts_the_mass_and_the_cart() -> None:
    cost = _cost()
    z = torch.tensor(
        [AWAY, _state(-0.5, (-1.65, -0.7)), _state(1.2, (1.2, -1.0)), _state(-0.5, (-0.5, -1.45))], dtype=F64
    )[None]
    terms = _terms(cost, z, beta=0.0)
    assert terms["off_screen"][0].tolist() == [0.0, 1.0, 0.0, 1.0]


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=5, max_size=5), st.floats(0.0, 5.0))
def test_uncertainty_is_beta_times_the_norm_of_the_position_std(sigma: list[float], beta: float) -> None:
    cost = _cost()
    z = torch.tensor([[AWAY]], dtype=F64)
    s = torch.tensor([[sigma]], dtype=F64)
    term = _terms(cost, z, s, beta)["uncertainty"]
    assert term.item() == pytest.approx(beta * float(np.linalg.norm(sigma[:3])), rel=1e-12, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(
    st.floats(0.1, 1.4) | st.floats(-1.4, -0.1),
    st.floats(-4.0, 4.0),
    st.floats(-1.0, 1.0),
    st.floats(0.5, 1.0),
    st.floats(0.3, 3.0),
    st.floats(0.1, 1.0),
)
def test_tension_is_what_the_cart_feels_through_the_pole(
    theta: float, omega: float, u: float, length: float, m_cart: float, m_pole: float
) -> None:
    """The mass's radial balance L·θ̇² + g·cos θ − ẍ·sin θ (the cost) equals the tension per unit mass the cart's
    own balance m_c·ẍ = F + T·sin θ gives, with ẍ from the point-mass cart-pole's Lagrangian."""
    s, c = np.sin(theta), np.cos(theta)
    force = g.FORCE_GEAR * u
    accel = (force + m_pole * s * (length * omega**2 + g.GRAVITY * c)) / (m_cart + m_pole * s**2)
    state = [0.2, 0.2 + length * s, g.RAIL_Y - length * c, 0.3, omega]
    later = [*state[:3], 0.3 + accel * g.CONTROL_DT, omega]  # the velocity one period later, positions held
    z = torch.tensor([[state, later]], dtype=F64)
    reference = (m_cart * accel - force) / (m_pole * s)
    assert _cost().tension(z)[0, 1].item() == pytest.approx(reference, rel=1e-9, abs=1e-9)


def test_slack_costs_its_weight_where_the_pole_would_push() -> None:
    """A mass 60° out, pivot accelerating toward it: below the threshold once ẍ > (g·cos 60° − threshold)/sin 60°."""
    cost = CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, slack_weight=1.5)
    assert cost.slack_tension == g.SLACK_TENSION  # the registered threshold
    theta = np.pi / 3
    critical = (g.GRAVITY * np.cos(theta) - g.SLACK_TENSION) / np.sin(theta)
    positions = [-0.8, -0.8 + np.sin(theta), -np.cos(theta)]
    velocities = np.cumsum([0.0, 0.9 * critical, 1.1 * critical, -1.0]) * g.CONTROL_DT
    z = torch.tensor([[[*positions, v, 0.0] for v in velocities]], dtype=F64)
    terms = _terms(cost, z, beta=0.0)
    assert terms["slack"][0].tolist() == [0.0, 0.0, 1.5, 0.0]  # the first step repeats the second's ẍ
    off = CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, slack_weight=0.0)
    assert _terms(off, z, beta=0.0)["slack"].abs().sum() == 0
    with pytest.raises(ValueError, match="slack weight"):
        CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, slack_weight=-1.0)


def test_the_cart_beyond_a_slider_stop_costs_the_weight_from_then_on() -> None:
    """The cart-pole's rail is endless, the env's slider is not: past either stop a plan pays at every step."""
    cost = CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, stop_weight=4.0)
    lo, hi = g.SLIDER_RANGE
    xs = [0.0, lo + 0.01, lo - 0.01, 0.0, hi + 0.01]
    z = torch.tensor([[_state(x, (x, -1.0)) for x in xs]], dtype=F64)
    assert cost.beyond_stops(z)[0].tolist() == [False, False, True, False, True]
    terms = _terms(cost, z, beta=0.0)
    assert terms["end_stop"][0].tolist() == [0.0, 0.0, 4.0, 4.0, 4.0]  # back inside, the plan has still hit it
    assert _cost().stop_weight == g.STOP_WEIGHT  # the registered weight
    with pytest.raises(ValueError, match="end-stop weight"):
        CartpoleTetherCost(tasks.Task.from_dict(TASK), "cpu", F64, stop_weight=-1.0)


def test_goal_state_of_every_test_task_reaches_without_touching() -> None:
    for task in tasks.test_tasks():
        cost = _cost(task)
        z = cost.goal_state()
        assert cost.reached(z[None, None]).item() and not cost.collides(z[None, None]).item()
        assert float(torch.hypot(z[1] - z[0], z[2])) == pytest.approx(g.TETHER_LENGTH)
        assert g.SLIDER_RANGE[0] <= float(z[0]) <= g.SLIDER_RANGE[1]


def test_float32_and_unbatched_inputs() -> None:
    cost = PlanningCost(_cost(dtype=torch.float32), POSITION_ENTRIES)
    z = torch.tensor([AWAY, TOUCH], dtype=torch.float32)
    total = cost(z, torch.zeros_like(z), torch.zeros(2, 1), 2.0)
    assert total.dtype == torch.float32 and total.shape == ()
    assert total.item() == pytest.approx(float(np.hypot(0.8, 0.5)) + float(np.hypot(0.0, 0.5)) + 10.0, rel=1e-6)
    with pytest.raises(ValueError):
        cost.reached(torch.zeros(3, 4))


def test_task_cost_agrees_with_the_env_cost_on_a_straight_tether() -> None:
    """On env states whose tether is straight, c(z, 0) at a first step equals c_env of the true state."""
    env = TetherEnv()
    compared = 0
    for seed in range(4):
        _, info = env.reset(seed=seed)
        cost = PlanningCost(_cost(info["task"]), POSITION_ENTRIES)
        rng = np.random.default_rng(seed)
        for _ in range(30):
            pts = info["tether_points"]
            bend = np.abs(np.diff(env.data.qpos[2:])).max() if g.N_LINKS > 1 else 0.0
            if np.abs(env.data.qpos[2:]).max() < 0.02 and bend < 0.02:  # straight: links in line with link 0
                z = torch.tensor(
                    [[[info["cart_position"][0], *info["mass_position"], info["cart_velocity"], 0.0]]], dtype=F64
                )
                c = cost(z, torch.zeros_like(z), torch.zeros(1, 1, 1, dtype=F64), 0.0).item()
                assert c == pytest.approx(info["env_cost"], abs=1e-9)
                compared += 1
            assert info["env_cost"] == pytest.approx(
                env_cost(info["mass_position"], info["cart_position"], pts, tasks.Task.from_dict(info["task"]), False)
            )
            _, _, terminated, truncated, info = env.step(rng.uniform(-0.3, 0.3, size=1))
            if terminated or truncated:
                break
    env.close()
    assert compared >= 4


# --------------------------------------------------------------------------------------------- the paper's cost


def _paper(task=TASK) -> PaperTetherCost:
    return PaperTetherCost.from_task(task, "cpu", F64)


def _paper_terms(z: torch.Tensor, sigma: torch.Tensor | None = None, beta: float = 0.0) -> dict[str, torch.Tensor]:
    return _terms(_paper(), z, sigma, beta, entries=None)  # the paper's σᶻ: every entry (the registered spec's)


def test_the_paper_cost_has_the_papers_terms_only() -> None:
    z = torch.tensor([[AWAY]], dtype=F64)
    assert list(_paper_terms(z)) == ["distance", "uncertainty", "off_screen", "collision"]


def test_the_paper_collision_is_a_per_step_indicator_of_the_straight_pole_touching_with_no_margin() -> None:
    """10 at each step the pole overlaps the target (radius + tether radius), none within the designed 0.1 m band."""
    gx, gy = TASK["goal"]
    touching = gx - (g.TARGET_RADIUS + g.TETHER_RADIUS) + 0.005  # a vertical pole hanging beside the target
    near = gx - (g.TARGET_RADIUS + g.TETHER_RADIUS) - 0.05  # inside the designed cost's margin, not touching
    z = torch.tensor(
        [[AWAY, _state(touching, (touching, gy - 0.5)), AWAY, _state(near, (near, gy - 0.5)), TOUCH]], dtype=F64
    )
    assert _paper_terms(z)["collision"][0].tolist() == [0.0, 10.0, 0.0, 0.0, 10.0]
    assert _terms(_cost(), z)["collision"][0].tolist() == [0.0, 10.0, 10.0, 10.0, 10.0]  # the designed: margin, memory


def test_the_paper_off_screen_is_one_per_step_outside_the_view_even_after_the_goal() -> None:
    paper = _paper()
    goal = paper.goal_state().tolist()
    outside = _state(-0.5, (-1.65, -0.7))  # the mass beyond the view's left edge
    z = torch.tensor([[outside, AWAY, goal, outside, AWAY]], dtype=F64)
    assert _paper_terms(z)["off_screen"][0].tolist() == [1.0, 0.0, 0.0, 1.0, 0.0]


def test_the_paper_goal_memory_switches_off_the_distance_only() -> None:
    """δ_g gates distToGoal alone: after the goal, a touch still costs 10 (the formula puts δ_g on one term)."""
    paper = _paper()
    goal = paper.goal_state()
    z = torch.tensor([[AWAY, goal.tolist(), AWAY, TOUCH]], dtype=F64)
    terms = _paper_terms(z)
    d_away = float(np.hypot(-0.5 - 0.3, -1.0 + 0.5))
    d_goal = float(torch.linalg.vector_norm(goal[1:3] - torch.tensor(TASK["goal"], dtype=F64)))
    assert torch.allclose(terms["distance"][0], torch.tensor([d_away, d_goal, 0.0, 0.0], dtype=F64))
    d_touch = float(np.hypot(0.0, -1.0 + 0.5))
    total = PlanningCost(paper, None)(z, torch.zeros_like(z), torch.zeros(1, 4, 1, dtype=F64), 0.0)
    assert total.item() == pytest.approx(d_away + d_goal + 10.0, rel=1e-12)  # the touch at t=3, no distance
    assert d_touch > 0  # the touch state is not at the goal: its distance was gated, not zero


@settings(max_examples=30, deadline=None)
@given(st.lists(st.floats(0.0, 3.0), min_size=5, max_size=5), st.floats(0.0, 5.0))
def test_the_paper_uncertainty_is_beta_times_the_norm_over_every_entry(sigma: list[float], beta: float) -> None:
    z = torch.tensor([[AWAY]], dtype=F64)
    term = _paper_terms(z, torch.tensor([[sigma]], dtype=F64), beta)["uncertainty"]
    assert term.item() == pytest.approx(beta * float(np.linalg.norm(sigma)), rel=1e-12, abs=1e-12)


def test_both_costs_are_registered_for_every_env_version_with_the_papers_beta() -> None:
    from lvspc_tether import plugin

    specs = {spec.id: spec for spec in plugin.lvspc_register_costs()}
    for env, version in (("tether", 2), ("tether", 1), ("tether_runon", 1), ("tether_heavy", 0)):
        designed, paper = specs[f"{env}-v{version}/cartpole"], specs[f"{env}-v{version}/cartpole_paper"]
        assert (designed.sigma_entries, paper.sigma_entries) == (POSITION_ENTRIES, None)
        assert paper.beta_max == designed.beta_max == 2.0
