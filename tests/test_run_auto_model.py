"""`lvspc run --model auto` runs the model `lvspc select` ranks first and keeps its ranking; a bad model for
`--model auto` or `switch_models` is refused in one line before anything is written."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from _toy_run import TOY_RUN, two_model_registry
from lvspc_core import cli
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL, TOY_SPRING_MODEL


def toy_options(cache: Path) -> list[str]:
    values = {k: v for k, v in TOY_RUN.items() if k not in ("model", "env", "episodes")}
    return [arg for k, v in {**values, "cache_dir": str(cache)}.items() for arg in ("--set", f"{k}={json.dumps(v) if not isinstance(v, str) else v}")]


def test_auto_runs_the_model_select_ranks_first(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "_registry", lambda strict=False: two_model_registry())
    out = tmp_path / "run"
    argv = ["run", "--model", "auto", "--env", TOY_ENV, "--preset", "smoke", "--episodes", "1", "--no-progress", "--out", str(out)]
    assert cli.main([*argv, *toy_options(tmp_path / "cache")]) == 0
    ranking = json.loads((out / "selection" / "selection.json").read_text())["ranking"]
    assert [r["model"] for r in ranking] == [TOY_MODEL, TOY_SPRING_MODEL]  # the right model first (tests/test_model_ranking.py)
    assert json.loads((out / "config.json").read_text())["model"] == TOY_MODEL
    assert json.loads(capsys.readouterr().out.rsplit("run directory", 1)[0])["model"] == TOY_MODEL


def test_auto_with_a_named_ensemble_is_refused_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "_registry", lambda strict=False: two_model_registry())
    argv = ["run", "--model", "auto", "--env", TOY_ENV, "--preset", "smoke", "--out", str(tmp_path / "run"), "--set", "perception_checkpoint=x.safetensors"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "drop perception_checkpoint" in err
    assert not (tmp_path / "run").exists()


def test_a_switch_model_with_no_cost_for_the_env_is_refused_in_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(cli, "_registry", lambda strict=False: two_model_registry())
    argv = ["run", "--model", TOY_MODEL, "--env", TOY_ENV, "--preset", "smoke", "--out", str(tmp_path / "run"), "--set", 'switch_models=["no_such_model"]']
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "no_such_model" in err, err
    assert not (tmp_path / "run").exists()
