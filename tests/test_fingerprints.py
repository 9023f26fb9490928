"""Seeded runs against stored values, so a change that moves a result fails here, naming what moved.

A seeded smoke-sized CURL run and a seeded LVSPC ``--preset smoke`` run on ``tether-v2`` (pinned: a new env
version must not move them) are reduced to what they did (per episode: success, steps, the true cost summed,
the agent's losses or LVSPC's ρ; per evaluation: each test task's success and steps) and compared with
tests/fingerprints.json. Nothing stored depends on how the code computes it, only on what the runs did.
When a change is meant to move a result, regenerate the stored values and commit them with it::

    LVSPC_WRITE_FINGERPRINTS=1 ./dev test tests/test_fingerprints.py
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import torch

from lvspc_core.config import resolve_config
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.harness.baseline import resolve_baseline_config, run_baseline
from lvspc_core.harness.results import read_jsonl
from lvspc_core.harness.runner import run

STORED = Path(__file__).with_name("fingerprints.json")
ENV = "tether-v2"
SEED = 0
#: Floats agree to this relative tolerance (last-bit differences between CPUs; a moved result is far off).
RTOL = 1e-4


@pytest.fixture(scope="module", autouse=True)
def _one_thread() -> Iterator[None]:
    """One intra-op thread: another count sums in another order, and RL amplifies the last bits."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _evaluations(out: Path) -> list[dict[str, Any]]:
    return [
        {"episode": e["episode"], "tasks": [{"success": t["success"], "steps": t["steps"]} for t in e["tasks"]]}
        for e in read_jsonl(out / "evaluations.jsonl")
    ]


def curl_fingerprint(out: Path) -> dict[str, Any]:
    registry = load_plugins(strict=False)
    config = resolve_baseline_config(registry, algo="curl", env=ENV, preset="smoke", seed=SEED)
    run_baseline(config, out, registry, progress=False)
    episodes = [
        {k: m[k] for k in ("episode", "success", "steps", "decisions", "env_cost", "losses")}
        for m in read_jsonl(out / "metrics.jsonl")
    ]
    return {"episodes": episodes, "evaluations": _evaluations(out)}


def lvspc_fingerprint(out: Path) -> dict[str, Any]:
    config = resolve_config("smoke", overrides={"model": "cartpole", "env": ENV, "seed": SEED, "cache_dir": str(out / "cache")})
    run(config, out / "run", load_plugins(strict=False), progress=False)
    episodes = [
        {k: m[k] for k in ("episode", "success", "steps", "env_cost", "rho")} for m in read_jsonl(out / "run" / "metrics.jsonl")
    ]
    return {"episodes": episodes, "evaluations": _evaluations(out / "run")}


def differences(stored: Any, now: Any, where: str = "") -> list[str]:
    """Every place where ``now`` moved from ``stored`` (floats within :data:`RTOL`), as ``path: stored → now``."""
    if isinstance(stored, dict) and isinstance(now, dict):
        out = [f"{where}.{k}: only {'stored' if k in stored else 'now'}" for k in sorted(stored.keys() ^ now.keys())]
        return out + [d for k in sorted(stored.keys() & now.keys()) for d in differences(stored[k], now[k], f"{where}.{k}")]
    if isinstance(stored, list) and isinstance(now, list):
        if len(stored) != len(now):
            return [f"{where}: {len(stored)} entries stored, {len(now)} now"]
        return [d for i, (s, n) in enumerate(zip(stored, now, strict=True)) for d in differences(s, n, f"{where}[{i}]")]
    if isinstance(stored, float) or isinstance(now, float):
        if isinstance(stored, int | float) and isinstance(now, int | float) and math.isclose(stored, now, rel_tol=RTOL, abs_tol=1e-9):
            return []
    elif stored == now:
        return []
    return [f"{where}: {stored!r} → {now!r}"]


@pytest.mark.parametrize("name", ["curl", "lvspc"])
def test_seeded_smoke_run_matches_its_stored_fingerprint(name: str, tmp_path: Path) -> None:
    now = json.loads(json.dumps((curl_fingerprint if name == "curl" else lvspc_fingerprint)(tmp_path)))
    stored = json.loads(STORED.read_text()) if STORED.exists() else {}
    if os.environ.get("LVSPC_WRITE_FINGERPRINTS"):
        STORED.write_text(json.dumps({**stored, name: now}, indent=1, sort_keys=True) + "\n")
        return
    assert name in stored, f"{STORED.name} has no {name!r} values: LVSPC_WRITE_FINGERPRINTS=1 ./dev test {Path(__file__).name}"
    moved = differences(stored[name], now, name)
    assert not moved, (
        f"the seeded {name} run on {ENV} moved ({len(moved)} values; if intended, regenerate with "
        f"LVSPC_WRITE_FINGERPRINTS=1 ./dev test tests/{Path(__file__).name}):\n  " + "\n  ".join(moved[:12])
    )
