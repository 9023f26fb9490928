"""The live TensorBoard view: ``lvspc run``, ``lvspc baseline`` and sweeps write OUT/tb/ event files whose scalars are the
rows of metrics.jsonl and evaluations.jsonl, read back with TensorBoard's own EventAccumulator; a resumed view
shows each episode once; switched off or without tensorboard, nothing is written and the run is unchanged."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from _toy_run import read_lines, toy_config, toy_registry

from lvspc_core.harness.live_view import TB_FOLDER, LiveView, scalars, tensorboard_available
from lvspc_core.harness.runner import run

event_accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")


def read_scalars(folder: Path) -> dict[str, list[tuple[int, float]]]:
    """Every scalar tag → [(step, value)], as TensorBoard shows them (earlier files purged where asked)."""
    acc = event_accumulator.EventAccumulator(str(folder), size_guidance={event_accumulator.SCALARS: 0})
    acc.Reload()
    return {tag: [(e.step, e.value) for e in acc.Scalars(tag)] for tag in acc.Tags()["scalars"]}


def test_scalars_flatten_the_numeric_leaves() -> None:
    row = {"episode": 3, "success": True, "rho": [1.5, 0.25], "sysid": {"nll_after": -2.0, "reason": "x"}, "tasks": [{"success": 1}], "p": float("nan")}
    assert scalars(row) == {"success": 1.0, "rho/0": 1.5, "rho/1": 0.25, "sysid/nll_after": -2.0}


def test_a_run_writes_its_records_as_scalars(tmp_path: Path) -> None:
    out = tmp_path / "run"
    run(toy_config(tmp_path / "cache"), out, toy_registry(), progress=False)
    tb = read_scalars(out / TB_FOLDER)
    metrics, evaluations = read_lines(out / "metrics.jsonl"), read_lines(out / "evaluations.jsonl")
    assert tb["train/success"] == [(m["episode"], float(m["success"])) for m in metrics]
    assert tb["train/steps"] == [(m["episode"], float(m["steps"])) for m in metrics]
    assert tb["train/rho/0"] == [(m["episode"], pytest.approx(m["rho"][0])) for m in metrics]
    assert tb["eval/success_rate"] == [(e["episode"], pytest.approx(e["success_rate"])) for e in evaluations]
    assert [s for s, _ in tb["eval/success_rate"]] == [0, 2, 3]


def test_switched_off_or_without_tensorboard_nothing_is_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    run(toy_config(tmp_path / "cache", tensorboard=False), tmp_path / "off", toy_registry(), progress=False)
    assert not (tmp_path / "off" / TB_FOLDER).exists()
    monkeypatch.setitem(sys.modules, "torch.utils.tensorboard", None)  # import fails as if not installed
    assert not tensorboard_available()
    run(toy_config(tmp_path / "cache"), tmp_path / "absent", toy_registry(), progress=False)
    assert not (tmp_path / "absent" / TB_FOLDER).exists()
    assert read_lines(tmp_path / "absent" / "metrics.jsonl") == read_lines(tmp_path / "off" / "metrics.jsonl")


def test_a_continued_view_shows_each_episode_once(tmp_path: Path) -> None:
    rows = [{"episode": k, "success": k % 2 == 0} for k in (1, 2, 3)]
    first = LiveView(tmp_path)
    first.write(rows[:2], [])
    del first  # the process that was killed
    second = LiveView(tmp_path)  # the resumed run rewrites every row from its restored record
    second.write(rows[:2], [])
    second.write(rows, [{"episode": 3, "success_rate": 0.5}])
    tb = read_scalars(tmp_path / TB_FOLDER)
    assert tb["train/success"] == [(1, 0.0), (2, 1.0), (3, 0.0)]
    assert tb["eval/success_rate"] == [(3, 0.5)]


def test_a_baseline_run_writes_its_records_as_scalars(tmp_path: Path) -> None:
    from test_baseline_harness import _config, baseline_registry

    from lvspc_core.harness.baseline import run_baseline

    registry = baseline_registry()
    run_baseline(_config(registry), tmp_path, registry, progress=False)
    tb = read_scalars(tmp_path / TB_FOLDER)
    metrics = read_lines(tmp_path / "metrics.jsonl")
    assert tb["train/success"] == [(m["episode"], float(m["success"])) for m in metrics]
    assert tb["train/losses/critic"] == [(m["episode"], pytest.approx(m["losses"]["critic"])) for m in metrics]
    assert [s for s, _ in tb["eval/success_rate"]] == [e["episode"] for e in read_lines(tmp_path / "evaluations.jsonl")]
    off = _config(registry, tensorboard=False)  # the --set switch of `lvspc baseline`
    assert off.tensorboard is False
    run_baseline(off, tmp_path / "off", registry, progress=False)
    assert not (tmp_path / "off" / TB_FOLDER).exists()


def test_every_run_of_a_sweep_has_its_view(tmp_path: Path) -> None:
    from _toy_run import REGISTRY_FACTORY, toy_sweep_spec

    from lvspc_core.harness.sweep import run_sweep

    spec = toy_sweep_spec(tmp_path / "cache", variants=["no-gp"], seeds="0-1")
    run_sweep(spec, tmp_path / "sweep", registry_factory=REGISTRY_FACTORY, log=lambda _: None)
    for seed in (0, 1):
        folder = tmp_path / "sweep" / "no-gp" / f"seed-{seed}"
        metrics = read_lines(folder / "metrics.jsonl")
        assert read_scalars(folder / TB_FOLDER)["train/success"] == [(m["episode"], float(m["success"])) for m in metrics]
