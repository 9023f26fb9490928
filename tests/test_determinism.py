"""Same seed, same machine, CPU → byte-identical metrics.jsonl and evaluations.jsonl; timings kept apart."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from _toy_run import read_lines, toy_config, toy_registry
from lvspc_core.harness.runner import run


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


def test_same_seed_gives_identical_metrics_and_another_seed_does_not(tmp_path: Path, cache: Path) -> None:
    registry = toy_registry()
    outs = {}
    for name, seed in (("a", 4), ("b", 4), ("c", 5)):
        outs[name] = tmp_path / name
        run(toy_config(cache, seed=seed, episodes=2), outs[name], registry, progress=False)

    for fname in ("metrics.jsonl", "evaluations.jsonl"):
        assert (outs["a"] / fname).read_bytes() == (outs["b"] / fname).read_bytes(), fname
    # the comparison can fail: another seed draws other episodes
    assert (outs["a"] / "metrics.jsonl").read_bytes() != (outs["c"] / "metrics.jsonl").read_bytes()

    metrics = read_lines(outs["a"] / "metrics.jsonl")
    assert [m["episode"] for m in metrics] == [1, 2]
    assert not [k for m in metrics for k in m if k.endswith("_s") or "time" in k]
    timings = read_lines(outs["a"] / "timings.jsonl")
    assert [t["episode"] for t in timings] == [1, 2]
    assert all(t["rollout_s"] > 0 and t["control_step_s"] > 0 for t in timings)
