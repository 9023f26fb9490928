"""The tethered-mass env against physics and geometry it must reproduce, with scripted action sequences."""

from __future__ import annotations

import math

import numpy as np
import pytest

from lvspc_cartpole import FRONT_VIEW
from lvspc_tether import geometry as g
from lvspc_tether import tasks
from lvspc_tether.env import TRUE_STATE_DIM, TetherEnv, unpack_true_state

#: A target nothing can reach (above the rail, beyond the tether's reach), for free-motion tests.
FAR = {"goal": [0.0, 1.5], "radius": g.TARGET_RADIUS}


@pytest.fixture
def env():
    e = TetherEnv(max_steps=300)
    yield e
    e.close()


def _crossing_period(x: np.ndarray, dt: float) -> np.ndarray:
    """Periods between upward zero crossings of x(t), linearly interpolated."""
    s = np.sign(x)
    idx = np.where((s[:-1] < 0) & (s[1:] > 0))[0]
    crossings = (idx + x[idx] / (x[idx] - x[idx + 1])) * dt
    return np.diff(crossings)


def _swing(env: TetherEnv, angle: float, steps: int) -> np.ndarray:
    """Release the straight tether at ``angle`` and record mass x relative to the cart."""
    env.reset(seed=0, options={"task": FAR, "init_cart_x": 0.0})
    env.data.qpos[1:] = 0.0
    env.data.qpos[1] = angle
    rel = []
    for _ in range(steps):
        info = env.step([0.0])[4]
        rel.append(info["mass_position"][0] - info["cart_position"][0])
        assert info["tether_extension"] > g.TAUT_FRACTION  # stays taut throughout
    return np.array(rel)


def test_taut_small_swing_on_a_held_pivot_has_the_pendulum_period(env: TetherEnv) -> None:
    """With the slider made immovable (a 10 t cart), small swings take 2π√(L/g) within 15% (measured: 1.4%)."""
    env.model.body_mass[env.model.body("cart").id] = 1e4
    periods = _crossing_period(_swing(env, 0.1, 90), g.CONTROL_DT)
    assert len(periods) >= 1
    assert np.allclose(periods, g.pendulum_period(), rtol=0.15)
    assert np.allclose(periods, g.pendulum_period(), rtol=0.03)


def test_taut_small_swing_on_a_free_cart_matches_the_cart_pendulum_frequency(env: TetherEnv) -> None:
    """Free slider: the coupled mode of a cart M and a pendulum m has ω² = (g/L)(M + m)/M."""
    m = g.MASS + g.TETHER_MASS
    omega = math.sqrt(g.GRAVITY / g.TETHER_LENGTH * (g.SLIDER_MASS + m) / g.SLIDER_MASS)
    periods = _crossing_period(_swing(env, 0.1, 90), g.CONTROL_DT)
    assert len(periods) >= 2
    assert np.allclose(periods, 2 * math.pi / omega, rtol=0.05)


def test_driving_the_tether_into_a_target_beside_the_cart_fails_the_episode(env: TetherEnv) -> None:
    task = {"goal": [0.45, -0.5], "radius": g.TARGET_RADIUS}  # beside the tether's middle, right of the cart
    _, info = env.reset(seed=1, options={"task": task, "init_cart_x": 0.0})
    assert not info["events"]["tether_collision"]
    for t in range(40):
        _, reward, terminated, truncated, info = env.step([1.0])
        if terminated:
            break
    assert terminated and not truncated
    assert info["failed"] and info["failure_reason"] == "tether_collision" and info["events"]["tether_collision"]
    assert not info["goal_reached"]
    # the mass lags behind the accelerating cart, so the slanted tether meets the target with the cart past it
    assert 0.45 - g.TARGET_RADIUS < info["cart_position"][0] < g.SLIDER_RANGE[1] and t < 20
    gap = np.min([np.linalg.norm(p - task["goal"]) for p in info["tether_points"]])
    assert gap < 0.5  # the touch is at the tether, near the target (not a false alarm far away)
    assert info["env_cost"] >= g.COLLISION_WEIGHT and reward == -info["env_cost"]
    with pytest.raises(RuntimeError):
        env.step([0.0])


def test_a_hand_made_target_on_the_rail_is_a_cart_touch(env: TetherEnv) -> None:
    task = {"goal": [0.5, 0.0], "radius": g.TARGET_RADIUS}
    env.reset(seed=1, options={"task": task, "init_cart_x": 0.0})
    for _ in range(40):
        _, _, terminated, _, info = env.step([1.0])
        if terminated:
            break
    assert info["failed"] and info["failure_reason"] == "cart_collision" and not info["events"]["tether_collision"]
    # the box's right edge reached the disk: centre gap = half width + radius (to one substep of travel)
    gap = 0.5 - info["cart_position"][0]
    assert g.CART_HALF_SIZE[0] + g.TARGET_RADIUS - 0.05 < gap < g.CART_HALF_SIZE[0] + g.TARGET_RADIUS


def test_goal_event_for_a_target_under_the_hanging_mass(env: TetherEnv) -> None:
    """The sampler never puts a target there, so the task is made by hand: the mass falls into it."""
    task = {"goal": [0.0, -1.0 - g.MASS_RADIUS - g.TARGET_RADIUS + 0.01], "radius": g.TARGET_RADIUS}
    _, info = env.reset(seed=2, options={"task": task, "init_cart_x": 0.0})
    assert info["goal_reached"] and info["events"]["goal_reached"] is True  # overlapping at reset already
    _, _, terminated, _, info = env.step([0.0])
    assert terminated and info["goal_reached"] and not info["failed"] and info["failure_reason"] is None
    assert info["env_cost"] == pytest.approx(np.linalg.norm(info["mass_position"] - task["goal"]))
    assert info["env_cost"] < g.GOAL_TOLERANCE


def test_off_screen_is_an_event_not_a_failure(env: TetherEnv) -> None:
    """Slam the cart into its right stop: the mass swings past the view's edge; the episode goes on."""
    _, info = env.reset(seed=3, options={"task": {"goal": [-1.0, -0.5]}, "init_cart_x": 0.3})
    seen = []
    for t in range(30):
        _, reward, terminated, truncated, info = env.step([1.0 if t < 14 else 0.0])
        seen.append(info["events"]["off_screen"])
        assert not terminated
        if info["events"]["off_screen"]:
            assert info["mass_position"][0] > g.VIEW_X[1]
            assert info["env_cost"] == pytest.approx(
                np.linalg.norm(info["mass_position"] - [-1.0, -0.5]) + g.OFF_SCREEN_WEIGHT
            )
    assert any(seen) and not all(seen)


def test_clipping_and_time_limit() -> None:
    runs = []
    for u in (1.0, 7.5):
        env = TetherEnv(max_steps=6)
        env.reset(seed=4, options={"task": FAR})
        out = [env.step(np.array([u])) for _ in range(6)]
        env.close()
        runs.append(out)
        assert [o[3] for o in out] == [False] * 5 + [True]  # truncated at the limit
    for a, b in zip(*runs):
        assert np.array_equal(a[4]["true_state"], b[4]["true_state"])
    env = TetherEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError):
        env.step(np.array([np.nan]))
    env.close()


def test_seeds_determine_the_episode() -> None:
    env = TetherEnv()
    first = [env.reset(seed=11)[1]["true_state"].copy()] + [env.step([0.3])[4]["true_state"].copy() for _ in range(5)]
    again = [env.reset(seed=11)[1]["true_state"].copy()] + [env.step([0.3])[4]["true_state"].copy() for _ in range(5)]
    other = env.reset(seed=12)[1]
    env.close()
    env.close()
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not np.array_equal(first[0], other["true_state"])


def test_true_state_layout(env: TetherEnv) -> None:
    _, info = env.reset(seed=5)
    parts = unpack_true_state(info["true_state"])
    assert info["true_state"].shape == (TRUE_STATE_DIM,)
    assert np.array_equal(parts["mass_position"], info["mass_position"])
    assert np.array_equal(parts["cart_position"], info["cart_position"])
    assert parts["qpos"][0] == info["cart_position"][0] and info["cart_position"][1] == g.RAIL_Y
    # hanging nearly straight: the mass is one tether length under the cart
    assert np.linalg.norm(info["mass_position"] - info["cart_position"]) == pytest.approx(g.TETHER_LENGTH, abs=2e-3)
    assert np.allclose(info["tether_points"][0], info["cart_position"])
    # the mass velocity agrees with a finite difference of its position over one substep-resolved step
    env.step([1.0])
    a = env.step([1.0])[4]
    b = env.step([1.0])[4]
    fd = (b["mass_position"] - a["mass_position"]) / g.CONTROL_DT
    assert np.allclose(0.5 * (a["mass_velocity"] + b["mass_velocity"]), fd, atol=0.05)


def test_camera_draws_the_mass_where_the_geometry_says(env: TetherEnv) -> None:
    """The brightest blob's centroid is where the shared front view (the cart-pole renderer's) puts the mass;
    gray levels are the documented ones."""
    for seed in range(3):
        obs, info = env.reset(seed=seed, options={"task": FAR})
        for _ in range(10):
            obs, *_, info = env.step([0.8])
        img = obs[0]
        rows, cols = np.nonzero(img > 0.99)
        r, c = FRONT_VIEW.world_to_pixel(*info["mass_position"])
        assert abs(rows.mean() - r) < 0.6 and abs(cols.mean() - c) < 0.6
        levels = {round(float(v), 2) for v in np.unique(img)}
        assert levels <= {round(v, 2) for v in (g.BACKGROUND_GRAY, g.RAIL_GRAY, g.CART_GRAY, g.TETHER_GRAY, g.MASS_GRAY, g.TARGET_GRAY)}
        assert img[0, 0] == pytest.approx(g.BACKGROUND_GRAY, abs=0.003)


def test_sampled_tasks_need_a_swing_and_start_clear() -> None:
    rng = np.random.default_rng(0)
    env = TetherEnv()
    for seed in range(40):
        _, info = env.reset(seed=seed)
        gx, gy = info["task"]["goal"]
        assert g.TARGET_X[0] <= gx <= g.TARGET_X[1] and g.TARGET_Y[0] <= gy <= g.TARGET_Y[1]
        assert not info["goal_reached"] and not info["failed"]
        # hanging still anywhere on the rail does not reach it
        assert abs(gy + g.TETHER_LENGTH) > g.GOAL_TOLERANCE + 0.04
        assert abs(info["cart_position"][0] - gx) >= g.TARGET_RADIUS + g.TETHER_RADIUS + g.INIT_CLEARANCE
    env.close()
    fixed = tasks.test_tasks()
    assert len(fixed) == g.N_TEST_TASKS == len({tuple(t["goal"]) for t in fixed})
    assert all(t["goal"] == [round(v, 2) for v in t["goal"]] for t in fixed)
    assert rng is not None


def _bang_bang(seed: int) -> list[float]:
    """Full force one way or the other, switching after 1-24 steps: slams the cart into its stops."""
    rng = np.random.default_rng(seed)
    out: list[float] = []
    while len(out) < g.MAX_STEPS:
        out += [float(rng.choice([-1.0, 1.0]))] * int(rng.integers(1, 25))
    return out[: g.MAX_STEPS]


def _slam(env: TetherEnv, seed: int) -> float:
    """Run one bang-bang episode with the target out of reach; the largest hinge speed (rad/s)."""
    env.reset(seed=seed, options={"task": FAR, "init_cart_x": 0.0})
    fastest = 0.0
    for u in _bang_bang(seed):
        qvel = unpack_true_state(env.step(np.array([u]))[4]["true_state"])["qvel"]
        fastest = max(fastest, float(np.abs(qvel[1:]).max()))
    return fastest


#: Bang-bang episodes whose chain whip made MuJoCo diverge at the previous version's 2.5 ms timestep
#: (2 of 400 such episodes did; at 1.25 ms none of 10,000 did (docs/tether.md, *Timestep and stability*), hinges below 460 rad/s).
WHIPPING_SEEDS = (49, 151)


def test_the_timestep_keeps_a_slammed_whipping_chain_finite() -> None:
    previous, current = TetherEnv(timestep=g.TIMESTEP_V1), TetherEnv()
    diverged = 0
    for seed in WHIPPING_SEEDS:
        try:
            _slam(previous, seed)
        except RuntimeError as exc:
            assert "MuJoCo became unstable" in str(exc) and "2.5 ms timestep" in str(exc)
            diverged += 1
        assert _slam(current, seed) < 1000.0  # finite, and no numerical blow-up (healthy whips stay < 500)
    previous.close()
    current.close()
    assert diverged >= 1  # the episodes do reach the motion the coarse timestep cannot integrate
    assert previous.substeps == 20 and current.substeps == 40 and current.model.opt.timestep == g.TIMESTEP


def test_a_timestep_that_does_not_divide_the_control_period_is_refused() -> None:
    with pytest.raises(ValueError, match="whole substeps"):
        TetherEnv(timestep=0.003)
