"""The reward modes on hand-made episodes: bounded-v1's step scale and its one failure charge, absorbing-v0's
charge for the steps left (the values the documented runs were made with)."""

from __future__ import annotations

import numpy as np
import pytest

from lvspc_core.bridges.rewards import REWARD_MODES, reward

LIMIT = 100


def _info(cost: float, failed: bool = False) -> dict[str, object]:
    return {"env_cost": cost, "failed": failed}


def _episode_return(costs: list[float], crash_at: int | None, mode: str) -> float:
    """Return of an episode paying ``costs[t]`` at step t + 1, failing at step ``crash_at`` (1-based) if given."""
    steps = crash_at or len(costs)
    return sum(reward(_info(costs[t], t + 1 == crash_at), t + 1, LIMIT, mode) for t in range(steps))  # type: ignore[arg-type]


def test_bounded_steps_are_minus_c_over_one_plus_c() -> None:
    costs = [0.0, 0.01, 0.5, 2.0, 12.0, 1e6]
    got = [reward(_info(c), 1, LIMIT, "bounded-v1") for c in costs]
    np.testing.assert_allclose(got, [0.0, -0.01 / 1.01, -1 / 3, -2 / 3, -12 / 13, -1e6 / (1e6 + 1)], rtol=1e-12)
    assert all(-1 < r <= 0 for r in got)


def test_bounded_failure_costs_the_same_early_and_late_and_more_than_any_episode_without_one() -> None:
    rng = np.random.default_rng(0)
    costs = list(rng.uniform(0.0, 15.0, LIMIT))
    early = reward(_info(costs[4], failed=True), 5, LIMIT, "bounded-v1")
    late = reward(_info(costs[94], failed=True), 95, LIMIT, "bounded-v1")
    assert early == late == -LIMIT
    worst_without = _episode_return([1e9] * LIMIT, None, "bounded-v1")  # every step as costly as can be
    for crash_at in (1, 5, 50, 95, LIMIT):
        assert _episode_return(costs, crash_at, "bounded-v1") < worst_without


def test_absorbing_charges_the_failing_steps_cost_for_every_step_left() -> None:
    assert reward(_info(10.0, failed=True), 10, LIMIT, "absorbing-v0") == pytest.approx(-10.0 * 91)
    assert reward(_info(10.0, failed=True), 95, LIMIT, "absorbing-v0") == pytest.approx(-10.0 * 6)
    assert reward(_info(2.0), 3, LIMIT, "absorbing-v0") == -2.0
    # the delay it rewards: ordinary steps cost 2, a touch 12, and the later touch costs less in all
    early, late = [2.0] * 4 + [12.0], [2.0] * 94 + [12.0]
    assert _episode_return(early, 5, "absorbing-v0") == pytest.approx(-(4 * 2 + 12 * 96))
    assert _episode_return(late, 95, "absorbing-v0") == pytest.approx(-(94 * 2 + 12 * 6))


def test_an_unknown_mode_is_refused() -> None:
    assert REWARD_MODES == ("absorbing-v0", "bounded-v1", "env-v1")
    with pytest.raises(ValueError, match="reward_mode must be one of"):
        reward(_info(1.0), 1, LIMIT, "bounded-v2")  # type: ignore[arg-type]


def test_env_v1_is_the_envs_own_reward_with_nothing_added() -> None:
    """DeepMind Control's scores are returns of its own reward: env-v1 passes -c through, failure or not."""
    for cost in (-1.0, -0.25, 0.0, 3.0):
        assert reward(_info(cost), 1, LIMIT, "env-v1") == -cost
    assert reward({**_info(2.0), "failed": True}, 5, LIMIT, "env-v1") == -2.0  # charged once, not absorbing
