"""End to end: `lvspc run --preset smoke` on the repository's own cart-pole / tethered-mass pairing."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.mark.slow
def test_smoke_run_cartpole_tether(tmp_path: Path) -> None:
    out = tmp_path / "run"
    env = {**os.environ, "LVSPC_CACHE": str(tmp_path / "cache"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    cmd = [sys.executable, "-m", "lvspc_core.cli", "run", "--model", "cartpole", "--env", "tether",
           "--preset", "smoke", "--seed", "3", "--out", str(out), "--no-progress"]
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    config = json.loads((out / "config.json").read_text())
    assert config["preset"] == "smoke" and config["variant"] == "full"
    metrics = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [m["episode"] for m in metrics] == list(range(1, config["episodes"] + 1))
    for m in metrics:
        assert 1 <= m["steps"] <= config["max_steps"]
        assert len(m["rho"]) == 3 and all(v > 0 for v in m["rho"][:2])
    summary = json.loads((out / "summary.json").read_text())
    assert [e["episode"] for e in summary["evaluations"]] == [0, config["episodes"]]
    assert all(0.0 <= e["success_rate"] <= 1.0 for e in summary["evaluations"])
    assert (out / "success.png").stat().st_size > 1000
    assert (out / "state.safetensors").exists()
    # the perception ensemble was trained once into the cache, and a second run reuses it
    cached = list((tmp_path / "cache" / "perception").glob("*/ready.json"))
    assert len(cached) == 1
