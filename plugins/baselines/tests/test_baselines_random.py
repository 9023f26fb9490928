"""``random``: uniform in the env's bounds, held for its action repeat, seeded, resumable, and a run the harness
evaluates like any baseline's."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy import stats

from lvspc_core.contracts.registry import load_plugins
from lvspc_core.contracts.specs import BaselineContext
from lvspc_core.harness.baseline import resolve_baseline_config, run_baseline

from baselines_toys import DotEnv, context, drive
from lvspc_baselines.random_policy import PRESETS, RandomAgent


def test_actions_are_uniform_in_the_bounds_whether_exploring_or_not() -> None:
    ctx = BaselineContext((1, 8, 8), np.array([-2.0, 0.0], np.float32), np.array([2.0, 0.5], np.float32), PRESETS["quick"], 3, torch.device("cpu"))
    agent = RandomAgent(ctx)
    frame = np.zeros((1, 8, 8), np.uint8)
    agent.reset(frame)
    a = np.array([agent.act(frame, explore=bool(i % 2)) for i in range(4000)])
    assert a.dtype == np.float32 and np.all(a >= ctx.action_low) and np.all(a <= ctx.action_high)
    for k in range(2):  # each coordinate uniform on its own interval (Kolmogorov-Smirnov)
        scale = ctx.action_high[k] - ctx.action_low[k]
        assert stats.kstest(a[:, k], "uniform", args=(ctx.action_low[k], scale)).pvalue > 1e-3
    assert abs(np.corrcoef(a[:, 0], a[:, 1])[0, 1]) < 0.05


def test_the_same_seed_draws_the_same_actions_and_a_reload_continues_them() -> None:
    frame = np.zeros((1, 16, 16), np.uint8)
    first, second = RandomAgent(context(PRESETS["quick"], seed=5)), RandomAgent(context(PRESETS["quick"], seed=5))
    assert [float(first.act(frame, True)[0]) for _ in range(5)] == [float(second.act(frame, True)[0]) for _ in range(5)]
    other = RandomAgent(context(PRESETS["quick"], seed=6))
    assert float(other.act(frame, True)[0]) != float(RandomAgent(context(PRESETS["quick"], seed=5)).act(frame, True)[0])
    log = drive(first, DotEnv(), episodes=2)
    assert first.episodes == 2 and first.steps == log.decisions > 0
    state = first.state_dict()
    resumed = RandomAgent(context(PRESETS["quick"], seed=5))
    resumed.load_state_dict(state)
    assert resumed.steps == first.steps and resumed.episodes == 2
    assert [float(resumed.act(frame, True)[0]) for _ in range(5)] == [float(first.act(frame, True)[0]) for _ in range(5)]
    with pytest.raises(ValueError, match="random"):
        resumed.load_state_dict({**state, "algorithm": "curl"})


def test_presets_hold_the_action_repeat_of_the_baselines_they_stand_beside() -> None:
    from lvspc_baselines import curl, planet

    assert PRESETS["quick"]["action_repeat"] == curl.PRESETS["quick"]["action_repeat"] == planet.PRESETS["quick"]["action_repeat"]
    assert PRESETS["paper"]["action_repeat"] == curl.PRESETS["paper"]["action_repeat"] == planet.PRESETS["paper"]["action_repeat"]


def test_a_run_on_the_tether_evaluates_the_test_tasks_and_writes_no_learning(tmp_path: Path) -> None:
    registry = load_plugins(strict=False)
    config = resolve_baseline_config(
        registry, algo="random", env="tether", preset="smoke", device="cpu",
        overrides={"episodes": 2, "eval_every": 2, "eval_tasks": 2, "max_steps": 24},
    )  # fmt: skip
    summary = run_baseline(config, tmp_path / "run", registry, progress=False)
    assert [e["episode"] for e in summary["evaluations"]] == [0, 2]
    assert all(0.0 <= e["success_rate"] <= 1.0 for e in summary["evaluations"])
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2 and all(row["losses"] == {} for row in rows)
