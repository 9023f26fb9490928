"""Sweeps: grid planning, the local process pool (2 workers), restart semantics, and a local Ray instance."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path
from typing import Any

import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from _kill import PATIENCE_S, gone, rerun_sweep_completes_every_episode_once, sweep_runs, sweep_stopped_after_its_first_records, wait_for
from _toy_run import REGISTRY_FACTORY, TESTS_DIR, read_lines, toy_registry, toy_sweep_spec
from lvspc_core import algorithm
from lvspc_core.config import ConfigError, config_to_dict
from lvspc_core.harness import runner
from lvspc_core.harness.report import report
from lvspc_core.harness.sweep import PlannedRun, SweepError, execute_run, make_spec, parse_seeds, plan, run_status, run_sweep


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


_spec = toy_sweep_spec


# ----------------------------------------------------------------------------------------------- planning


@given(st.sets(st.integers(0, 60), min_size=1, max_size=20))
@settings(max_examples=60, deadline=None)
def test_seed_ranges_round_trip(seeds: set[int]) -> None:
    ordered = sorted(seeds)
    parts, start = [], ordered[0]
    for a, b in zip(ordered, ordered[1:] + [None]):
        if b != a + 1:
            parts.append(f"{start}-{a}" if a > start else f"{start}")
            start = b
    assert parse_seeds(",".join(parts)) == tuple(ordered)


@pytest.mark.parametrize("text", ["", "3-1", "a", "1,1", "0-2,2"])
def test_bad_seed_ranges_are_refused(text: str) -> None:
    with pytest.raises(ConfigError, match="seeds"):
        parse_seeds(text)


def test_sweep_file_and_options_plan_the_grid(tmp_path: Path) -> None:
    file = tmp_path / "sweep.toml"
    file.write_text(
        '[sweep]\ntasks = ["cartpole/tether", "rigid_link/rope"]\nvariants = ["full", "no-gp"]\nseeds = "0-2"\n'
        'preset = "smoke"\n\n[run]\nepisodes = 3\n[run.mppi]\nsamples = 50\n'
    )
    spec = make_spec(file, seeds="4,7", run={"mppi.horizon": 8})
    assert spec.tasks == (("cartpole", "tether"), ("rigid_link", "rope")) and spec.seeds == (4, 7)
    runs = plan(spec, tmp_path / "out")
    assert len(runs) == 2 * 2 * 2
    first = runs[0]
    assert first.out == tmp_path / "out" / "cartpole-tether" / "full" / "seed-4"
    assert (first.config.episodes, first.config.mppi.samples, first.config.mppi.horizon) == (3, 50, 8)
    assert {(r.variant, r.seed) for r in runs if r.model == "rigid_link"} == {("full", 4), ("full", 7), ("no-gp", 4), ("no-gp", 7)}
    single = plan(make_spec(model="cartpole", env="tether", variants=["gp-mean"], seeds="1"), tmp_path / "o")
    assert single[0].out == tmp_path / "o" / "gp-mean" / "seed-1"
    assert single[0].name == "cartpole/tether gp-mean seed 1"
    # a run that switches between models is named by all of them, as its report labels it
    (switching,) = plan(make_spec(model="cartpole", env="tether", variants=["full"], seeds="0", run={"switch_models": ["elastic_pendulum=e.safetensors"]}), tmp_path / "s")
    assert switching.name == "cartpole+elastic_pendulum/tether full seed 0"
    with pytest.raises(ConfigError, match="set by the sweep grid"):
        make_spec(run={"seed": 3})
    with pytest.raises(ConfigError, match="variants"):
        make_spec(variants=["full", "nope"])


@pytest.mark.parametrize(
    ("line", "field"),
    [('workers = "2"', "workers"), ("seeds = [0, 1.5]", "seeds"), ("threads_per_run = 1.0", "threads_per_run"), ('variants = "full"', "variants")],
)
def test_a_sweep_file_value_of_the_wrong_type_is_named_not_coerced(tmp_path: Path, line: str, field: str) -> None:
    file = tmp_path / "sweep.toml"
    file.write_text(f'[sweep]\nmodel = "cartpole"\nenv = "tether"\n{line}\n')
    with pytest.raises(ConfigError, match=field):
        make_spec(file)


# ----------------------------------------------------------------------------------------------- local pool


def _stop_during_episode_2(planned: PlannedRun, monkeypatch: pytest.MonkeyPatch) -> None:
    """Run ``planned`` in this process until Ctrl-C arrives during episode 2, as a killed sweep leaves a run."""
    original = algorithm.Controller.learn

    def interrupted(self: algorithm.Controller, data: list[Any], progress: bool = False) -> dict[str, Any]:
        if len(data) == 2:
            raise KeyboardInterrupt
        return original(self, data, progress)

    monkeypatch.setattr(algorithm.Controller, "learn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        runner.run(planned.config, planned.out, toy_registry(), progress=False)
    monkeypatch.undo()


def test_local_pool_sweep_shares_perception_resumes_a_stopped_run_and_skips_finished_ones(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "sweep"
    spec = _spec(cache, variants=["full", "no-gp"], seeds="0", workers=2, run={"record_episodes": [1]})
    runs = plan(spec, out)

    # One run stopped by Ctrl-C during episode 2, as a killed sweep would leave it; the other is new.
    stopped = runs[1]
    _stop_during_episode_2(stopped, monkeypatch)
    assert [m["episode"] for m in read_lines(stopped.out / "metrics.jsonl")] == [1]
    assert run_status(stopped) == "partial" and run_status(runs[0]) == "new"

    result = run_sweep(spec, out, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
    assert result.ok, [o.error for o in result.outcomes]
    assert [o.status for o in result.outcomes] == ["done"] * 2
    for r in runs:
        assert [m["episode"] for m in read_lines(r.out / "metrics.jsonl")] == [1, 2]
        assert json.loads((r.out / "config.json").read_text()) == config_to_dict(r.config)
        assert (r.out / "episodes" / "episode-0001.npz").exists()
    assert len(list((cache / "perception").glob("*/ready.json"))) == 1  # one ensemble for the whole grid
    grid = json.loads((out / "sweep.json").read_text())
    assert [(g["variant"], g["seed"], g["status"]) for g in grid["runs"]] == [("full", 0, "done"), ("no-gp", 0, "done")]
    assert grid["spec"]["seeds"] == [0]

    stamps = {r.out: (r.out / "summary.json").stat().st_mtime_ns for r in runs}
    again = run_sweep(spec, out, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
    assert [o.status for o in again.outcomes] == ["skipped"] * 2
    assert stamps == {r.out: (r.out / "summary.json").stat().st_mtime_ns for r in runs}

    with pytest.raises(SweepError, match="another configuration"):
        run_sweep(_spec(cache, variants=["full"], seeds="0", run={"episodes": 3}), out, registry_factory=REGISTRY_FACTORY)

    files = report(out)
    table = files.markdown.read_text()
    assert "| episodes | full | no-gp |" in table and "Sweep of 2 runs" in table
    assert files.plot.stat().st_size > 5000
    assert sorted(v.relative_to(out).as_posix() for v in files.videos) == sorted(
        f"videos/{r.variant}/seed-{r.seed}/episode-0001.gif" for r in runs
    )


def test_a_run_another_sweep_started_or_finished_since_the_plan_is_continued_not_redone(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two sweeps on one --out: a run planned as new that the other one started is resumed, one it finished is
    left alone (before, the first raised "already holds a run")."""
    (planned,) = plan(_spec(cache, variants=["full"], seeds="0"), tmp_path / "sweep")
    _stop_during_episode_2(planned, monkeypatch)
    assert run_status(planned) == "partial"

    summary = execute_run(config_to_dict(planned.config), str(planned.out), False, REGISTRY_FACTORY)  # planned as new
    assert [m["episode"] for m in read_lines(planned.out / "metrics.jsonl")] == [1, 2]
    stamp = (planned.out / "summary.json").stat().st_mtime_ns
    assert execute_run(config_to_dict(planned.config), str(planned.out), False, REGISTRY_FACTORY) == summary
    assert (planned.out / "summary.json").stat().st_mtime_ns == stamp


# ----------------------------------------------------------------------------------------------- ray


def _listening(port: int) -> set[str]:
    """The addresses (hex, as /proc/net/tcp* writes them) on which something listens on ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, _, hexport = local.partition(":")
            if state == "0A" and int(hexport, 16) == port:
                found.add(address)
    return found


def test_ray_sweep_on_a_local_instance_it_starts_on_loopback_only(tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ray = pytest.importorskip("ray", reason="the Ray backend needs the optional extra lvspc-core[ray]")
    # the local instance's workers inherit this environment: they import the toy registry from tests/
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    try:
        out = tmp_path / "sweep"
        spec = _spec(cache, variants=["no-gp"], seeds="0-1", backend="ray", run={"episodes": 1})
        result = run_sweep(spec, out, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
        assert result.ok, [o.error for o in result.outcomes]
        host, _, port = ray.get_runtime_context().gcs_address.rpartition(":")
        assert host == "127.0.0.1" and [n["NodeManagerAddress"] for n in ray.nodes()] == ["127.0.0.1"]
        if Path("/proc/net/tcp").exists():  # the GCS port is bound to 127.0.0.1 (or ::ffff:127.0.0.1), not to all
            assert _listening(int(port)) <= {"0100007F", "0000000000000000FFFF00000100007F"}, _listening(int(port))
            assert _listening(int(port))
        for r in plan(spec, out):
            assert [m["episode"] for m in read_lines(r.out / "metrics.jsonl")] == [1]
            assert run_status(r) == "done"
        again = run_sweep(spec, out, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
        assert [o.status for o in again.outcomes] == ["skipped", "skipped"]
    finally:
        ray.shutdown()


# ----------------------------------------------------------------------------------------------- CLI and Ctrl-C


def test_cli_sweep_builds_the_spec_from_its_options(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lvspc_core import cli
    from lvspc_core.harness import sweep

    seen: dict[str, Any] = {}

    def fake_run_sweep(spec: Any, out: Path) -> Any:
        seen["spec"], seen["out"] = spec, out
        return sweep.SweepResult(out, [])

    monkeypatch.setattr(sweep, "run_sweep", fake_run_sweep)
    argv = ["sweep", "--model", "cartpole", "--env", "tether", "--variants", "full,no-gp,gp-mean", "--seeds", "0-4",
            "--preset", "quick", "--episodes", "7", "--set", "mppi.samples=200", "--workers", "2", "--out", str(tmp_path / "o")]
    assert cli.main(argv) == 0
    spec = seen["spec"]
    assert spec.tasks == (("cartpole", "tether"),) and spec.variants == ("full", "no-gp", "gp-mean")
    assert spec.seeds == (0, 1, 2, 3, 4) and spec.workers == 2 and spec.backend == "local"
    assert spec.run == {"mppi.samples": 200, "episodes": 7} and seen["out"] == tmp_path / "o"
    assert cli.main(["sweep", "--seeds", "4-1"]) == 2  # a usage error, not a traceback
    assert cli.main(["report", str(tmp_path / "nothing-here")]) == 2


def test_ctrl_c_marks_unfinished_runs_interrupted(tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lvspc_core.harness import sweep

    spec = _spec(cache, variants=["no-gp"], seeds="0-2")

    def interrupted_after_one(spec: Any, todo: Any, statuses: Any, factory: Any) -> Any:
        yield sweep.RunOutcome(todo[0], "done", summary={"evaluations": [{"success_rate": 0.5}]})
        raise KeyboardInterrupt

    monkeypatch.setattr(sweep, "_execute_local", interrupted_after_one)
    monkeypatch.setattr(sweep, "prepare_perception", lambda runs, registry, log: None)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
    statuses = [r["status"] for r in json.loads((tmp_path / "sweep.json").read_text())["runs"]]
    assert statuses == ["done", "interrupted", "interrupted"]


def test_sigterm_to_the_sweep_stops_its_workers_and_records_the_interruption(tmp_path: Path, cache: Path) -> None:
    """``kill PID`` of the sweep (the parent only, as a scheduler or a user would) used to leave its pool
    workers running their runs unseen; now they stop with it and the rerun continues."""
    out = tmp_path / "sweep"
    with sweep_stopped_after_its_first_records(out, cache) as (proc, worker):
        proc.send_signal(signal.SIGTERM)
        os.kill(worker, signal.SIGCONT)
        proc.wait(timeout=PATIENCE_S)
        wait_for(lambda: gone(worker), "the pool worker ends with the stopped sweep")
    statuses = [r["status"] for r in json.loads((out / "sweep.json").read_text())["runs"]]
    assert "interrupted" in statuses and set(statuses) <= {"interrupted", "done"}
    rerun_sweep_completes_every_episode_once(out, cache)


def test_sigkill_of_the_parent_only_leaves_no_worker_and_starts_no_queued_run(tmp_path: Path, cache: Path) -> None:
    """A parent killed without cleanup (kill -9 of the sweep alone) while its worker sits between an episode's
    records and its state: the worker notices and exits, the second run, already queued to that worker, never
    starts, and the rerun records every episode once."""
    out = tmp_path / "sweep"
    with sweep_stopped_after_its_first_records(out, cache) as (proc, worker):
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=PATIENCE_S)
        os.kill(worker, signal.SIGCONT)
        wait_for(lambda: gone(worker), "the pool worker exits after its parent was killed")
        second = sweep_runs(out, cache)[1]
        assert not (second.out / "run.log").exists(), "a queued run started after its parent was gone"
    rerun_sweep_completes_every_episode_once(out, cache)


def test_a_sweep_killed_with_sigkill_continues_when_rerun(tmp_path: Path, cache: Path) -> None:
    """The whole process group (parent and pool worker) is killed mid-run, as a lost machine would be."""
    out = tmp_path / "sweep"
    with sweep_stopped_after_its_first_records(out, cache) as (proc, _):
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=PATIENCE_S)
    first = sweep_runs(out, cache)[0]
    assert run_status(first) == "partial"
    statuses = {r["dir"]: r["status"] for r in json.loads((out / "sweep.json").read_text())["runs"]}
    assert set(statuses.values()) == {"pending"}  # the killed parent never wrote an outcome
    rerun_sweep_completes_every_episode_once(out, cache)
