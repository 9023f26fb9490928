"""``lvspc diagnose select_check``: a selection's ranking against run folders, the validation gate.

The run folders are written here with known evaluation records, so every number has a reference computed
independently (NumPy's mean and sample standard deviation).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lvspc_core.cli import main
from lvspc_core.diagnostics._load import RunLoadError
from lvspc_core.diagnostics.select_check import check

ENV = "toy_track-v0"


def write_run(root: Path, model: str, seed: int, rates: dict[int, float], env: str = ENV) -> Path:
    """A run folder as ``lvspc sweep`` leaves it, with only the files the check reads."""
    run = root / model / "full" / f"seed-{seed}"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"model": model, "seed": seed, "variant": "full"}))
    (run / "plugins.json").write_text(json.dumps({"env": env}))
    (run / "evaluations.jsonl").write_text("".join(json.dumps({"episode": e, "success_rate": r}) + "\n" for e, r in rates.items()))
    return run


def selection(*models: str) -> dict[str, object]:
    return {"env": ENV, "ranking": [{"rank": i, "model": m} for i, m in enumerate(models, start=1)]}


def sweep(root: Path, model: str, per_seed: list[list[float]], episodes: tuple[int, ...] = (0, 5, 10)) -> list[Path]:
    return [write_run(root, model, s, dict(zip(episodes, rates))) for s, rates in enumerate(per_seed)]


def test_success_is_the_seed_mean_of_each_runs_mean_over_the_evaluations(tmp_path: Path) -> None:
    a = [[1.0, 0.8, 0.9], [0.6, 0.7, 1.0], [0.9, 0.9, 0.6]]
    b = [[0.2, 0.5, 0.3], [0.4, 0.1, 0.0], [0.3, 0.3, 0.6]]
    runs = sweep(tmp_path, "alpha", a) + sweep(tmp_path, "beta", b)
    result = check(selection("alpha", "beta"), runs, episodes=(0, 5, 10))
    for measured, rates in zip(result.models, (a, b)):
        per_run = np.mean(rates, axis=1)
        assert measured.per_seed == pytest.approx(per_run)
        assert measured.mean == pytest.approx(per_run.mean())
        assert measured.standard_error == pytest.approx(per_run.std(ddof=1) / np.sqrt(len(per_run)))
    assert result.passed and result.best.model == "alpha"


def test_only_the_requested_evaluations_count(tmp_path: Path) -> None:
    runs = [write_run(tmp_path, "alpha", 0, {0: 0.0, 5: 1.0, 7: 1.0}), write_run(tmp_path, "beta", 0, {0: 1.0, 5: 0.5, 7: 0.0})]
    assert [m.mean for m in check(selection("alpha", "beta"), runs, episodes=(0, 5)).models] == [0.5, 0.75]


def test_the_gate_fails_when_a_lower_ranked_model_is_clearly_better(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    sweep(tmp_path, "alpha", [[0.2, 0.2, 0.2], [0.3, 0.3, 0.3]])
    sweep(tmp_path, "beta", [[0.9, 0.9, 0.9], [0.8, 0.8, 0.8]])
    (tmp_path / "selection.json").write_text(json.dumps(selection("alpha", "beta")))
    out = tmp_path / "check.json"
    code = main(["diagnose", "select_check", str(tmp_path / "selection.json"), str(tmp_path / "alpha"), str(tmp_path / "beta"),
                 "--episodes", "0,5,10", "--json", str(out)])
    assert code == 1
    assert "gate FAIL: ranked first alpha, highest success beta" in capsys.readouterr().out
    assert json.loads(out.read_text())["best"] == "beta"


def test_successes_within_the_larger_standard_error_count_as_equal(tmp_path: Path) -> None:
    # alpha: 0.5 ± 0.2 (seeds 0.3, 0.7); beta: 0.6 ± 0.0 — 0.1 apart, closer than alpha's standard error
    runs = sweep(tmp_path, "alpha", [[0.3] * 3, [0.7] * 3]) + sweep(tmp_path, "beta", [[0.6] * 3, [0.6] * 3])
    result = check(selection("alpha", "beta"), runs, episodes=(0, 5, 10))
    assert result.best.model == "beta" and result.passed
    # the same gap with both spreads below it fails
    tight = sweep(tmp_path / "tight", "alpha", [[0.49] * 3, [0.51] * 3]) + sweep(tmp_path / "tight", "beta", [[0.6] * 3, [0.6] * 3])
    assert not check(selection("alpha", "beta"), tight, episodes=(0, 5, 10)).passed


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda root: [write_run(root, "alpha", 0, {0: 1.0}, env="other-v1"), write_run(root, "beta", 0, {0: 1.0})], "a run on other-v1"),
        (lambda root: [write_run(root, "alpha", 0, {0: 1.0})], "no runs of beta"),
        (lambda root: [write_run(root, "alpha", 0, {5: 1.0}), write_run(root, "beta", 0, {0: 1.0})], "no evaluation at episode(s) 0"),
        (lambda root: [write_run(root, "gamma", 0, {0: 1.0})], "model 'gamma' is not in the selection"),
        (lambda root: [write_run(root, "alpha", 0, {0: 1.0}), write_run(root / "again", "alpha", 0, {0: 1.0})], "a second run of alpha"),
    ],
)
def test_runs_that_do_not_answer_the_selection_are_refused(tmp_path: Path, make, message: str) -> None:
    with pytest.raises(RunLoadError, match=message.replace("(", r"\(").replace(")", r"\)")):
        check(selection("alpha", "beta"), make(tmp_path), episodes=(0,))


def test_a_folder_without_runs_is_one_clear_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "selection.json").write_text(json.dumps(selection("alpha")))
    (tmp_path / "empty").mkdir()
    assert main(["diagnose", "select_check", str(tmp_path / "selection.json"), str(tmp_path / "empty")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no run folder" in err[0]
