"""``lvspc diagnose``: the diagnostics are found by name and study a tiny finished toy run made here.

The reference for the ablation is the run itself: its controller before training (nominal ρ, no GP, the run's
seed) is exactly the ``nominal`` setting, so that setting must reproduce the run's own first evaluation, task by
task. The events diagnostic's counts are checked against the runner's own per-episode event counts, and its AUC
against SciPy's Mann–Whitney U.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.stats import mannwhitneyu

from _toy_run import toy_config, toy_registry
from lvspc_core import algorithm, diagnostics
from lvspc_core.cli import main
from lvspc_core.diagnostics import ablation, events
from lvspc_core.diagnostics._load import FinishedRun, RunLoadError, load_run
from lvspc_core.harness import runner

TOY_PLUGIN = """
from lvspc_core.testing.toys import ToyPlugin
plugin = ToyPlugin()
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A finished 3-episode `full` toy run (it fits a GP), evaluated on 2 test tasks."""
    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("diagnose")
    runner.run(toy_config(root / "cache", variant="full"), root / "run", toy_registry(), progress=False)
    return root / "run"


@pytest.fixture
def finished(run_dir: Path) -> FinishedRun:
    return load_run(run_dir, toy_registry())


def test_every_diagnostic_module_is_listed_with_its_description(capsys: pytest.CaptureFixture[str]) -> None:
    assert {"ablation", "events"} <= set(diagnostics.names())
    assert main(["diagnose", "--list"]) == 0
    listed = dict(line.split("  ", 1) for line in capsys.readouterr().out.splitlines())
    for name in diagnostics.names():
        module = diagnostics.load(name)
        assert listed[name] == module.DESCRIPTION
        parser = argparse.ArgumentParser()
        module.add_arguments(parser)  # each takes run folders and its own options
        assert callable(module.run)


def test_an_unknown_diagnostic_or_a_folder_without_a_run_is_one_usage_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["diagnose", "ablatoin", str(tmp_path)]) == 2
    assert "no diagnostic 'ablatoin'; choose one of" in capsys.readouterr().err
    assert main(["diagnose", "ablation", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "holds no run (no config.json)" in err[0]
    with pytest.raises(RunLoadError, match="not a finished run"):
        (tmp_path / "config.json").write_text("{}")
        load_run(tmp_path, toy_registry())


def test_the_nominal_setting_reproduces_the_runs_first_evaluation(finished: FinishedRun) -> None:
    assert finished.has_gp, "the toy run should have fitted a GP, or the GP settings are not exercised"
    seed = finished.config.seed
    rows = {r.setting: r for r in ablation.ablate([finished], [seed], list(ablation.SETTINGS), tasks=2)}
    assert set(rows) == set(ablation.SETTINGS)
    first = finished.evaluations[0]
    assert first["episode"] == 0
    assert rows["nominal"].rates == (first["success_rate"],)
    assert rows["nominal"].failures == dict(Counter(t["failure_reason"] for t in first["tasks"] if not t["success"]))
    assert rows["learned"].rho == tuple(finished.summary["final_rho"])


def test_ablation_skips_the_gp_settings_for_a_run_without_a_gp(finished: FinishedRun) -> None:
    without = dataclasses.replace(finished, state={**finished.state, "controller": {**finished.state["controller"], "gp": None}})
    rows = ablation.ablate([without], [0], list(ablation.SETTINGS), tasks=1)
    assert [r.setting for r in rows] == ["learned", "nominal"]


def test_events_pair_each_decision_with_its_frame_and_count_as_the_runner(finished: FinishedRun) -> None:
    got = events.episodes(finished, seed=0, tasks=2)
    env = finished.pairing.env.factory()
    try:  # the same controller through the runner's own evaluation, without recording or the info wrapper
        reference = algorithm.evaluate(finished.controller(0), env, env.test_tasks()[:2], finished.beta_max, finished.max_steps)
    finally:
        env.close()
    assert [e.outcome for e in got] == [t["failure_reason"] or "success" for t in reference["tasks"]]
    assert [e.fired for e in got] == [t["events"] for t in reference["tasks"]]
    for episode, task in zip(got, reference["tasks"]):
        assert len(episode.events) == len(episode.sigma_y) == len(episode.sigma_z) == task["steps"]
        assert np.isfinite(episode.sigma_y).all() and np.isfinite(episode.sigma_z).all()  # the run has a GP
        for name, steps in episode.fired.items():  # decisions read the reset's frame, not the last step's
            assert sum(d[name] for d in episode.events[1:]) <= steps
    outcome_rows = [line for line in events.table(got)[2:] if line.startswith("| ")]
    outcome_rows = outcome_rows[: outcome_rows.index(next(r for r in outcome_rows if r.startswith("| event")))]
    assert sum(int(row.split("|")[2]) for row in outcome_rows) == 2


def test_auc_is_the_mann_whitney_statistic() -> None:
    rng = np.random.default_rng(3)
    positive, negative = rng.normal(0.5, 1.0, 40).round(1), rng.normal(0.0, 1.0, 60).round(1)  # rounded: ties
    u = mannwhitneyu(positive, negative, alternative="two-sided").statistic
    assert events.auc(positive, negative) == pytest.approx(u / (positive.size * negative.size), abs=1e-12)
    assert np.isnan(events.auc(positive, np.array([])))


def test_the_command_line_runs_a_diagnostic_on_an_installed_plugins_run(run_dir: Path, fake_dist, capsys: pytest.CaptureFixture[str]) -> None:
    fake_dist("lvspc-toy", "1.0.0", {"toy": "diagnose_toy_plugin:plugin"}, {"diagnose_toy_plugin": TOY_PLUGIN})
    assert main(["diagnose", "ablation", str(run_dir), "--seeds", "0", "--settings", "nominal", "--tasks", "2"]) == 0
    out = capsys.readouterr().out
    assert "| run | final ρ | last | setting |" in out and "nominal" in out


def test_sigma_map_is_the_gps_one_step_sigma_on_the_grid(finished: FinishedRun) -> None:
    from lvspc_core.diagnostics.sigma_map import sigma_map

    gp = finished.controller(0).gp
    model = finished.pairing.model
    m = sigma_map(gp, model.state_names, model.observation_dim, model.control_dim, "x", "v", (-1.0, 1.0), (-0.5, 0.5), {}, [0.3], 5)
    # The reference: gpytorch's own predictive variance (not the cached path MPPI and the map use) at each cell.
    gx, gy = np.meshgrid(m.xs, m.ys)
    z = torch.tensor(np.stack([gx.ravel(), gy.ravel()], 1), dtype=torch.float32)
    sigma = gp.gpytorch_variance(z, torch.full((z.shape[0], 1), 0.3)).sqrt().numpy().reshape(5, 5, 2)
    np.testing.assert_allclose(m.observed, sigma[..., 0], rtol=2e-3)
    np.testing.assert_allclose(m.unobserved, sigma[..., 1], rtol=2e-3)
    box = m.inside((-0.1, 0.6, -0.3, 0.3))
    assert box.sum() == 2 * 3 and box[2, 3] and not box[0, 0]  # x ∈ {0, 0.5}, v ∈ {-0.25, 0, 0.25}
