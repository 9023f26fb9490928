"""Reports: aggregation over seeds against numpy, the Markdown tables, the success and returns figures."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.harness.report import PublishedReturn, ReportError, aggregate, find_runs, report
from lvspc_core.harness.results import RunDirectory, atomic_write_json

EPISODES = [0, 5, 10]


def _fake_run(root: Path, variant: str, seed: int, rates: list[float], finished: bool = True, model: str | None = "cartpole", env: str = "tether") -> Path:
    """A run directory as the runner leaves it, with chosen success rates (no run needed)."""
    rd = RunDirectory(root)
    config = {"model": model, "env": env, "variant": variant, "seed": seed, "episodes": EPISODES[-1], "mppi": {"samples": 10}}
    atomic_write_json(rd.config, config)
    atomic_write_json(rd.plugins, {"versions": {"lvspc-cartpole": "0.1.0"}, "providers": {"model": "lvspc-cartpole 0.1.0"}})
    evaluations = [{"episode": k, "success_rate": r, "tasks": []} for k, r in zip(EPISODES, rates)]
    rd.write_lines(rd.evaluations, evaluations)
    rd.write_lines(rd.metrics, [{"episode": 1, "success": False, "failure_reason": "tether touched the target at step 7", "gp_failure": "x"}])
    rd.write_lines(rd.timings, [{"episode": 1, "control_step_s": 0.02}])
    if finished:
        atomic_write_json(rd.summary, {"episodes": EPISODES[-1], "evaluations": [{"episode": e["episode"], "success_rate": e["success_rate"]} for e in evaluations], "timings": {"rollout_s": 10.0, "gp_s": 4.0}})
    return root


@given(st.lists(st.lists(st.sampled_from([0.0, 0.1, 0.3, 0.5, 0.9, 1.0]), min_size=3, max_size=3), min_size=1, max_size=5))
@settings(max_examples=25, deadline=None)
def test_aggregate_is_mean_min_max_over_seeds(tmp_path_factory: pytest.TempPathFactory, rates: list[list[float]]) -> None:
    root = tmp_path_factory.mktemp("sweep")
    for seed, r in enumerate(rates):
        _fake_run(root / "full" / f"seed-{seed}", "full", seed, r)
    c = aggregate(find_runs(root))[("cartpole", "tether")]["full"]
    table = np.asarray(rates)
    np.testing.assert_array_equal(c.episodes, EPISODES)
    np.testing.assert_allclose(c.mean, table.mean(axis=0))
    np.testing.assert_array_equal(c.low, table.min(axis=0))
    np.testing.assert_array_equal(c.high, table.max(axis=0))
    assert c.seeds == tuple(range(len(rates)))


def test_a_run_stopped_before_its_first_evaluation_adds_no_seed(tmp_path: Path) -> None:
    _fake_run(tmp_path / "full" / "seed-0", "full", 0, [0.5, 0.6, 0.7])
    _fake_run(tmp_path / "full" / "seed-1", "full", 1, [], finished=False)
    runs = find_runs(tmp_path)
    assert len(runs) == 2  # both are found (and listed in the report's run table)
    c = aggregate(runs)[("cartpole", "tether")]["full"]
    assert c.seeds == (0,)
    np.testing.assert_array_equal(c.count, [1, 1, 1])


def test_the_figure_draws_points_not_every_seed_has_reached_hollow_and_off_the_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes

    from lvspc_core.harness.report import plot_curves

    _fake_run(tmp_path / "full" / "seed-0", "full", 0, [0.5, 0.6, 0.7])
    rd = RunDirectory(_fake_run(tmp_path / "full" / "seed-1", "full", 1, [0.1, 0.2, 0.3], finished=False))
    rd.write_lines(rd.evaluations, [{"episode": k, "success_rate": r, "tasks": []} for k, r in zip(EPISODES[:2], [0.1, 0.2])])
    lines: list[tuple[list[int], list[float], object, object]] = []
    bands: list[list[int]] = []
    real_plot, real_fill = matplotlib.axes.Axes.plot, matplotlib.axes.Axes.fill_between
    monkeypatch.setattr(matplotlib.axes.Axes, "plot", lambda ax, x, y, **kw: (lines.append((list(x), list(y), kw.get("mfc"), kw.get("ls"))), real_plot(ax, x, y, **kw))[1])
    monkeypatch.setattr(matplotlib.axes.Axes, "fill_between", lambda ax, x, lo, hi, **kw: (bands.append(list(x)), real_fill(ax, x, lo, hi, **kw))[1])
    assert plot_curves(aggregate(find_runs(tmp_path)), tmp_path / "f.png").exists()
    # episodes 0 and 5 have both seeds (mean, joined, banded); episode 10 only seed 0's 0.7: hollow, unjoined
    assert lines == [([0, 5], [pytest.approx(0.3), pytest.approx(0.4)], None, "-"), ([10], [0.7], "none", "none")]
    assert bands == [[0, 5]]


def test_every_variant_keeps_one_colour_of_its_own_in_every_figure() -> None:
    from matplotlib.colors import to_hex

    from lvspc_core.harness.report import VARIANT_COLOURS, variant_colour

    named = {v: to_hex(variant_colour(v)) for v in VARIANT_COLOURS}
    assert len(set(named.values())) == len(named)  # the named variants never share one
    assert variant_colour("curl-pretrained") == variant_colour("curl")
    for other in ("sac", "dreamer", "my-baseline"):  # an unnamed variant: not a named one's, and stable
        assert to_hex(variant_colour(other)) not in named.values() and variant_colour(other) == variant_colour(other)


def test_runs_of_two_sweeps_on_one_out_are_all_found(tmp_path: Path) -> None:
    """The second sweep's ``sweep.json`` lists only its grid; the first one's runs still count, listed runs first."""
    for variant, seed in (("full", 0), ("full", 1), ("gp-mean", 0)):
        _fake_run(tmp_path / variant / f"seed-{seed}", variant, seed, [0.5, 0.6, 0.7])
    atomic_write_json(tmp_path / "sweep.json", {"spec": {}, "runs": [{"dir": "gp-mean/seed-0"}]})
    runs = find_runs(tmp_path)
    assert [(r.config["variant"], r.config["seed"]) for r in runs] == [("gp-mean", 0), ("full", 0), ("full", 1)]


def test_sweep_report_table_figure_and_partial_runs(tmp_path: Path) -> None:
    _fake_run(tmp_path / "full" / "seed-0", "full", 0, [0.0, 0.4, 0.8])
    _fake_run(tmp_path / "full" / "seed-1", "full", 1, [0.2, 0.6, 1.0])
    _fake_run(tmp_path / "no-gp" / "seed-0", "no-gp", 0, [0.0, 0.2, 0.3])
    partial = _fake_run(tmp_path / "no-gp" / "seed-1", "no-gp", 1, [0.1, 0.3], finished=False)  # still running
    grid = [{"dir": f"{v}/seed-{s}"} for v in ("full", "no-gp") for s in (0, 1)]
    atomic_write_json(tmp_path / "sweep.json", {"spec": {}, "runs": grid})

    files = report(tmp_path)
    text = files.markdown.read_text()
    assert "| episodes | full | no-gp |" in text
    assert "| 5 | 0.50 [0.40, 0.60] | 0.25 [0.20, 0.30] |" in text
    assert "| 10 | 0.90 [0.80, 1.00] | 0.30 [0.30, 0.30] (1/2) |" in text  # the partial run has not reached 10
    assert "running or stopped (resume it)" in text and "`no-gp/seed-1`" in text
    assert "| tether touched the target | 4 |" in text and "gp 4" in text
    assert "| rollout | 30.0 | 10.0 |" in text  # three finished runs with timings
    assert "Varies between runs: seed, variant" in text and "lvspc-cartpole | 0.1.0" in text
    image = iio.imread(files.plot)
    assert image.ndim == 3 and image.shape[0] > 200 and image.shape[1] > 300
    assert files.videos == []
    assert RunDirectory(partial).summary.exists() is False


def test_report_of_a_single_run_and_of_nothing(tmp_path: Path) -> None:
    run = _fake_run(tmp_path / "run", "gp-mean", 3, [0.0, 0.5, 0.5])
    text = report(run).markdown.read_text()
    assert text.startswith("# Run cartpole/tether gp-mean seed 3")
    assert "| 5 | 0.50 [0.50, 0.50] |" in text
    with pytest.raises(ReportError, match="holds no run"):
        report(tmp_path / "empty")


def test_returns_table_is_each_variants_mean_and_std_over_seeds_by_episode_and_env_steps(tmp_path: Path) -> None:
    returns = {0: [8.0, 10.0, 5.0], 10: [300.0, 420.0, 100.0]}  # seed -> return at evaluations 0, 1, 2
    for seed, values in returns.items():
        rd = RunDirectory(_fake_run(tmp_path / "curl" / f"seed-{seed}", "curl", seed, [0.0, 0.0, 0.0], env="dmc_cartpole_swingup"))
        rd.write_lines(rd.evaluations, [
            {"episode": k, "env_steps": 1000 * k, "success_rate": 0.0, "mean_return": v, "tasks": []} for k, v in zip(EPISODES, values)
        ])  # fmt: skip
    text = report(tmp_path).markdown.read_text()
    table = np.asarray(list(returns.values()))
    for k, episode in enumerate(EPISODES):
        cell = f"{table[:, k].mean():.1f} ± {table[:, k].std():.1f} (2)"
        assert f"| {episode} | {1000 * episode} | {cell} |" in text
    assert "## Returns" not in report(_fake_run(tmp_path / "lvspc", "full", 0, [0.5, 0.5, 0.5])).markdown.read_text()


def test_returns_figure_draws_each_variant_at_its_env_steps_and_the_published_returns_with_their_bars(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes

    from lvspc_core.harness.report import plot_returns, return_curves

    steps = {0: [0, 900, 2100], 1: [0, 1100, 1900]}  # seed -> env steps at evaluations 0, 1, 2
    returns = {0: [8.0, 100.0, 400.0], 1: [10.0, 300.0, 600.0]}
    for seed in steps:
        rd = RunDirectory(_fake_run(tmp_path / "curl" / f"seed-{seed}", "curl", seed, [0.0] * 3, env="dmc_cartpole_swingup"))
        evaluations = [{"episode": k, "env_steps": s, "success_rate": 0.0, "mean_return": v, "tasks": []} for k, s, v in zip(EPISODES, steps[seed], returns[seed])]
        rd.write_lines(rd.evaluations, evaluations[: 3 - seed])  # seed 1 is still going: no third evaluation yet
    published = [PublishedReturn.parse(t) for t in ("CURL@100000=582±146", "CURL @ 500_000 = 841 +- 45", "pixel SAC@100000=419")]
    files = report(tmp_path, video=False, published=published)
    assert files.returns_plot == tmp_path / "report-returns.png" and iio.imread(files.returns_plot).shape[1] > 400
    assert "(report-returns.png)" in files.markdown.read_text()
    lines: list[tuple[list[float], list[float], object]] = []
    bars: list[tuple[list[float], list[float], list[float], str]] = []
    real_plot, real_errorbar = matplotlib.axes.Axes.plot, matplotlib.axes.Axes.errorbar
    monkeypatch.setattr(matplotlib.axes.Axes, "plot", lambda ax, x, y, **kw: (lines.append((list(x), list(y), kw.get("mfc"))), real_plot(ax, x, y, **kw))[1])
    monkeypatch.setattr(matplotlib.axes.Axes, "errorbar", lambda ax, x, y, yerr, **kw: (bars.append((list(x), list(y), list(yerr), kw["label"])), real_errorbar(ax, x, y, yerr=yerr, **kw))[1])
    plot_returns(return_curves(find_runs(tmp_path)), tmp_path / "f.png", published)
    # the mean over seeds at the mean of their env steps; the third evaluation only seed 0 has: hollow
    assert lines == [([0.0, 1000.0], [9.0, 200.0], None), ([2100.0], [400.0], "none")]
    assert bars == [([100000, 500000], [582.0, 841.0], [146.0, 45.0], "CURL (published)"), ([100000], [419.0], [0.0], "pixel SAC (published)")]
    assert report(_fake_run(tmp_path / "lvspc", "full", 0, [0.5, 0.5, 0.5])).returns_plot is None


@given(
    label=st.text(st.characters(categories=("L", "N", "Zs"), exclude_characters="@="), min_size=1, max_size=12).filter(str.strip),
    steps=st.integers(0, 10**7),
    mean=st.floats(-1e4, 1e4, allow_nan=False).map(lambda v: round(v, 2)),
    spread=st.none() | st.floats(0, 1e3, allow_nan=False).map(lambda v: round(v, 2)),
)
def test_a_published_return_reads_back_what_was_written(label: str, steps: int, mean: float, spread: float | None) -> None:
    text = f"{label}@{steps}={mean}" + ("" if spread is None else f"±{spread}")
    assert PublishedReturn.parse(text) == PublishedReturn(label.strip(), steps, mean, spread)


@pytest.mark.parametrize("text", ["CURL@100k=582", "CURL=582", "@100000=582", "CURL@100000=", "CURL@100000=582±", "CURL@1e5=582"])
def test_a_malformed_published_return_names_the_format(text: str) -> None:
    with pytest.raises(ReportError, match="LABEL@ENV_STEPS=MEAN or LABEL@ENV_STEPS=MEAN±SPREAD"):
        PublishedReturn.parse(text)


def test_one_panel_and_one_table_per_task(tmp_path: Path) -> None:
    _fake_run(tmp_path / "a" / "full" / "seed-0", "full", 0, [0.0, 0.5, 1.0])
    _fake_run(tmp_path / "b" / "full" / "seed-0", "full", 0, [0.0, 0.1, 0.2], model="rigid_link", env="rope")
    one = iio.imread(report(tmp_path / "a").plot)
    files = report(tmp_path)
    text = files.markdown.read_text()
    assert "**cartpole / tether**" in text and "**rigid_link / rope**" in text
    assert "| 10 | 0.20 [0.20, 0.20] |" in text and "| 10 | 1.00 [1.00, 1.00] |" in text
    both = iio.imread(files.plot)
    assert both.shape[1] > 1.8 * one.shape[1]  # two panels side by side


def test_a_baseline_without_a_model_joins_its_envs_one_model_and_no_other(tmp_path: Path) -> None:
    """A from-scratch baseline on an env two models pair with has model "-": it reports beside the runs of the
    one model the report holds on that env (its pre-trained twin), and keeps a panel of its own beside two."""
    _fake_run(tmp_path / "rope" / "planet", "planet", 0, [0.0, 0.4, 0.9], model=None, env="rope")
    _fake_run(tmp_path / "rope" / "planet-pretrained", "planet-pretrained", 0, [0.0, 0.0, 0.1], model="rigid_link", env="rope")
    _fake_run(tmp_path / "tether" / "curl", "curl", 0, [0.0, 0.1, 0.2], model=None)
    text = report(tmp_path).markdown.read_text()
    assert "**rigid_link / rope**" in text and "**- / rope**" not in text
    assert "| episodes | planet | planet-pretrained |" in text and "| 10 | 0.90 [0.90, 0.90] | 0.10 [0.10, 0.10] |" in text
    assert "**- / tether**" in text  # no model on its env to join

    _fake_run(tmp_path / "rope" / "free", "full", 0, [0.5, 0.5, 0.5], model="free_ends", env="rope")
    text = report(tmp_path).markdown.read_text()
    assert "**- / rope**" in text and "**rigid_link / rope**" in text and "**free_ends / rope**" in text


def test_test_task_table_counts_failures_per_task_and_variant(tmp_path: Path) -> None:
    """Counted against a hand tally: task 1 fails twice in `full` (two reasons), once in `no-gp`; task 0 never."""
    def outcome(task: int, reason: str | None) -> dict[str, object]:
        return {"task": task, "success": reason is None, "failure_reason": reason}

    plan = {
        ("full", 0): [[outcome(0, None), outcome(1, "tether_collision at step 9")], [outcome(0, None), outcome(1, None)]],
        ("full", 1): [[outcome(0, None), outcome(1, "time limit")], [outcome(0, None), outcome(1, None)]],
        ("no-gp", 0): [[outcome(0, None), outcome(1, "tether_collision at step 3")], [outcome(0, None), outcome(1, None)]],
    }
    for (variant, seed), evaluations in plan.items():
        rd = RunDirectory(_fake_run(tmp_path / variant / f"seed-{seed}", variant, seed, [0.5, 1.0]))
        rd.write_lines(rd.evaluations, [{"episode": k, "success_rate": 0.5, "tasks": t} for k, t in zip(EPISODES, evaluations)])
    text = report(tmp_path, video=False).markdown.read_text()
    assert "| test task | full | no-gp |" in text
    assert "| 0 | 0 / 4 | 0 / 2 |" in text
    assert "| 1 | 2 / 4 (tether_collision 1, time limit 1) | 1 / 2 (tether_collision 1) |" in text


def test_test_task_table_says_when_no_evaluation_recorded_tasks(tmp_path: Path) -> None:
    _fake_run(tmp_path / "full" / "seed-0", "full", 0, [0.5, 0.6, 0.7])  # evaluations with "tasks": []
    assert "No evaluation recorded its test tasks yet." in report(tmp_path, video=False).markdown.read_text()


def test_learning_table_means_event_steps_per_variant_and_shows_each_runs_rho(tmp_path: Path) -> None:
    """Against a hand tally: `full` spends (4 + 2 + 0) / 3 = 2.0 steps in the gust per episode over its two
    seeds, `no-gp` 5.0; ρ after the first and the last episode per run; a baseline has events but no ρ."""
    plan = {
        ("full", 0): [(4, [1.0, 0.5]), (2, [2.0, 1.0])],
        ("full", 1): [(0, [1.5, 0.5])],
        ("no-gp", 0): [(5, [1.0, 0.5]), (5, [1.0, 0.5])],
    }
    for (variant, seed), episodes in plan.items():
        rd = RunDirectory(_fake_run(tmp_path / variant / f"seed-{seed}", variant, seed, [0.5, 1.0]))
        rows = [{"episode": i + 1, "success": False, "events": {"in_gust": g, "goal_reached": 0}, "rho": rho} for i, (g, rho) in enumerate(episodes)]
        rd.write_lines(rd.metrics, rows)
    baseline = RunDirectory(tmp_path / "curl" / "seed-0")
    atomic_write_json(baseline.config, {"algo": "curl", "model": "cartpole", "env": "tether", "variant": "curl", "seed": 0, "episodes": 10})
    baseline.write_lines(baseline.metrics, [{"episode": 1, "success": True, "events": {"in_gust": 1, "goal_reached": 1}}])
    text = report(tmp_path, video=False).markdown.read_text()
    section = text.split("## What the learning did")[1].split("## ")[0]
    assert "| variant | episodes | goal_reached | in_gust |" in section
    assert "| full | 3 | 0.0 | 2.0 |" in section and "| no-gp | 2 | 0.0 | 5.0 |" in section
    assert "| curl | 1 | 1.0 | 1.0 |" in section
    assert "| full seed 0 | (1.00, 0.50) | (2.00, 1.00) | 2 |" in section
    assert "| full seed 1 | (1.50, 0.50) | (1.50, 0.50) | 1 |" in section
    assert "curl seed" not in section


def test_lvspc_report_refuses_a_malformed_published_return_in_one_line_and_writes_nothing(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from lvspc_core import cli

    _fake_run(tmp_path / "curl" / "seed-0", "curl", 0, [0.0] * 3)
    assert cli.main(["report", str(tmp_path), "--no-video", "--published", "CURL@100k=582"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "'CURL@100k=582'" in err[0] and "e.g. CURL@100000=582±146" in err[0]
    assert not (tmp_path / "report.md").exists()
    assert cli.main(["report", str(tmp_path), "--no-video", "--published", "CURL@100000=582±146"]) == 0
