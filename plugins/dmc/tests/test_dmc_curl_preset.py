"""CURL's ``dmc`` preset on the DMC envs: CURL's action repeat, its 100k-step budget, and one shortened run through
the harness, which reports DMC's return at every evaluation."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lvspc_core.contracts.registry import load_plugins
from lvspc_core.harness.baseline import resolve_baseline_config, run_baseline
from lvspc_core.harness.results import RunError, read_jsonl

from lvspc_dmc.suite import CURL_ACTION_REPEAT

ENV = "dmc_cartpole_swingup_100"


@pytest.fixture(scope="module")
def registry():
    return load_plugins(strict=False)


def test_the_dmc_preset_is_curls_cartpole_budget_and_action_repeat(registry) -> None:
    config = resolve_baseline_config(registry, algo="curl", env=ENV, preset="dmc", device="cpu")
    assert config.hyperparameters["action_repeat"] == CURL_ACTION_REPEAT["cartpole"] == 8
    assert config.episodes * registry.env(ENV).max_steps == 100_000  # CURL's "100k env steps"
    assert (config.eval_every, config.eval_tasks, config.max_steps) == (10, None, None)  # 10k steps, all 10 seeds


def test_a_shortened_dmc_run_reports_the_return_at_each_evaluation_in_episodes_and_env_steps(registry, tmp_path: Path) -> None:
    short = {"episodes": 2, "eval_every": 1, "eval_tasks": 2, "max_steps": 48, "init_steps": 1, "batch_size": 4, "hidden_dim": 32}
    config = resolve_baseline_config(registry, algo="curl", env=ENV, preset="dmc", device="cpu", overrides=short)
    summary = run_baseline(config, tmp_path, registry, progress=False)
    metrics = read_jsonl(tmp_path / "metrics.jsonl")
    assert [m["steps"] for m in metrics] == [48, 48] and [m["decisions"] for m in metrics] == [6, 6]
    assert json.loads((tmp_path / "config.json").read_text())["reward_mode"] == "env-v1"  # DMC's own reward
    assert metrics[-1]["losses"]["curl_loss"] > 0  # updates ran on CURL's 84x84 crops of the 100x100 frames
    assert [(e["episode"], e["env_steps"]) for e in summary["evaluations"]] == [(0, 0), (1, 48), (2, 96)]
    for evaluation in read_jsonl(tmp_path / "evaluations.jsonl"):
        returns = [t["return"] for t in evaluation["tasks"]]
        assert all(0.0 <= r <= 48 for r in returns) and evaluation["mean_return"] == pytest.approx(np.mean(returns))
    assert summary["evaluations"][-1]["mean_return"] == pytest.approx(evaluation["mean_return"])


def test_the_dmc_preset_on_frames_it_cannot_crop_is_refused_in_one_line(registry, tmp_path: Path) -> None:
    config = resolve_baseline_config(registry, algo="curl", env="dmc_cartpole_swingup_84", preset="dmc", device="cpu")
    with pytest.raises(RunError, match=r"crop_size 84 leaves no room to crop 84x84 frames.*dmc_\*_100"):
        run_baseline(config, tmp_path, registry, progress=False)
