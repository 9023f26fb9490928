"""``tether_runon`` against the plain tether env: the same task, with episodes that end only at the goal or the
time limit (the paper's), a touch costing 10 for each step it happens in."""

from __future__ import annotations

import numpy as np
import pytest

from lvspc_core.bridges.gym_export import LvspcEnv
from lvspc_core.contracts.registry import load_plugins

from lvspc_tether import geometry as g
from lvspc_tether.env import RunOnTetherEnv, TetherEnv

#: Above and right of the hanging tether: full force drives the slanted tether through it (3 touching steps),
#: and with the force off after the first touch the mass swings clear of it to the time limit.
BESIDE = {"goal": [0.3, -0.3], "radius": g.TARGET_RADIUS}
#: Lower down: with full force the tether touches for 3 steps, then the mass swings into the goal.
THROUGH = {"goal": [0.45, -0.5], "radius": g.TARGET_RADIUS}


def _drive(env: TetherEnv | LvspcEnv, task: dict, release: bool, steps: int) -> list[tuple[float, bool, bool, dict]]:
    """Full force; with ``release``, none from the first touch on."""
    env.reset(seed=1, options={"task": task, "init_cart_x": 0.0})
    out, touched = [], False
    for _ in range(steps):
        action = np.array([0.0 if release and touched else 1.0], dtype=np.float32)
        _, reward, terminated, truncated, info = env.step(action)
        out.append((float(reward), terminated, truncated, info))
        touched = touched or info["events"]["tether_collision"]
        if terminated or truncated:
            break
    return out


def test_a_touch_ends_the_plain_episode_and_is_only_a_cost_in_the_run_on_one() -> None:
    plain, runon = TetherEnv(), RunOnTetherEnv(max_steps=30)
    try:
        strict = _drive(plain, BESIDE, True, 30)
        going = _drive(runon, BESIDE, True, 30)
    finally:
        plain.close()
        runon.close()
    first = len(strict) - 1  # the plain env's failing step
    assert strict[first][3]["failed"] and strict[first][1]
    # the same physics up to that step (the plain env stops its last step at the touching substep)
    for (_, _, _, a), (_, _, _, b) in zip(strict[:first], going[:first], strict=True):
        assert np.allclose(a["true_state"], b["true_state"])
        assert a["env_cost"] == b["env_cost"]
    assert going[first][3]["events"]["tether_collision"]  # the run-on env sees the same touch ...
    assert going[first][3]["env_cost"] >= g.COLLISION_WEIGHT  # ... and charges it ...
    assert not going[first][1] and not going[first][3]["failed"]  # ... without ending or failing
    assert going[first][3]["failure_reason"] is None
    assert len(going) == 30 and going[-1][2] and not going[-1][1]  # to the time limit
    for reward, _, _, info in going:  # 10 exactly in the steps that touched, on top of distance and off-screen
        touched = info["events"]["tether_collision"] or info["events"]["cart_collision"]
        rest = info["env_cost"] - g.COLLISION_WEIGHT * touched
        assert 0 <= rest < 10 and reward == -info["env_cost"]
    assert sum(info["events"]["tether_collision"] for *_, info in going) == 3  # touched for 3 steps, then clear


def test_the_goal_after_a_touch_ends_a_run_on_episode_as_a_success() -> None:
    env = RunOnTetherEnv()
    try:
        steps = _drive(env, THROUGH, False, 40)
    finally:
        env.close()
    _, terminated, truncated, info = steps[-1]
    assert terminated and not truncated and info["goal_reached"] and not info["failed"]
    assert sum(info["events"]["tether_collision"] for *_, info in steps) == 3


@pytest.mark.parametrize("mode", ["absorbing-v0", "bounded-v1"])
def test_the_bridge_charges_a_run_on_touch_per_step_not_as_a_failure(mode: str) -> None:
    """The plain env's failure is charged as one (lvspc_core.bridges.rewards: the rest of the time limit at once, or
    -T); the run-on env has no failure, so every reward is that step's own c_env's."""
    registry = load_plugins()
    plain = LvspcEnv(registry.env("tether"), reward_mode=mode)  # type: ignore[arg-type]
    runon = LvspcEnv(registry.env("tether_runon"), max_steps=30, reward_mode=mode)  # type: ignore[arg-type]
    try:
        strict, going = _drive(plain, BESIDE, True, 30), _drive(runon, BESIDE, True, 30)
    finally:
        plain.close()
        runon.close()
    r_fail, _, _, info = strict[-1]
    step = (lambda c: -c) if mode == "absorbing-v0" else (lambda c: -c / (1 + c))
    failure = -info["env_cost"] * (1 + g.MAX_STEPS - len(strict)) if mode == "absorbing-v0" else -g.MAX_STEPS
    assert info["failed"] and r_fail == pytest.approx(failure)
    assert len(going) == 30 and all(r == pytest.approx(step(info["env_cost"])) for r, _, _, info in going)
    assert any(info["env_cost"] > 10 for _, _, _, info in going)  # it touched, and ran on
