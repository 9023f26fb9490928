"""How an episode's end is named in metrics.jsonl: the env's own time limit is a time limit."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from _toy_run import toy_config, toy_registry
from lvspc_core import runner
from lvspc_core.testing.toys import ToyTrackEnv


def test_env_truncation_is_reported_as_a_time_limit(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    torch.set_num_threads(1)
    monkeypatch.setattr(ToyTrackEnv, "max_steps", 2)  # the env truncates long before the run's max_steps (12)
    config = toy_config(tmp_path / "cache", episodes=1, eval_tasks=1, variant="no-gp")
    runner.run(config, tmp_path / "run", toy_registry(), progress=False)
    [episode] = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert episode["steps"] == 2 and not episode["success"]
    assert episode["failure_reason"] == "time limit"
