"""End to end: `lvspc run --model rigid_link --env rope --preset smoke`, shortened to 12-step episodes and one
evaluation task so that it costs well under a minute of a quiet machine (PyBullet steps dominate)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lvspc_core.contracts.registry import load_plugins

INSTALLED = load_plugins()


@pytest.mark.slow
@pytest.mark.skipif("rigid_link" not in INSTALLED.names("model"), reason="lvspc-rigid-link is not installed")
def test_smoke_run_rigid_link_rope(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "LVSPC_CACHE": str(tmp_path / "cache")}
    cmd = [sys.executable, "-m", "lvspc_core.cli", "run", "--model", "rigid_link", "--env", "rope",
           "--preset", "smoke", "--seed", "1", "--out", str(out),
           "--set", "max_steps=12", "--set", "eval_tasks=1"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    config = json.loads((out / "config.json").read_text())
    assert (config["model"], config["env"], config["preset"]) == ("rigid_link", "rope", "smoke")
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["episode"] for m in metrics] == list(range(1, config["episodes"] + 1))
    for m in metrics:
        assert 1 <= m["steps"] <= 12
        assert m["rho"] == []  # no parameters: system identification has nothing to fit
        assert set(m["events"]) >= {"goal_reached", "snagged", "obstacle_contact"}
    summary = json.loads((out / "summary.json").read_text())
    assert [e["episode"] for e in summary["evaluations"]] == [0, config["episodes"]]
    assert summary["final_rho"] == []
