"""A kill at any write point of a run or a sweep loses no episode: the rerun records every episode exactly once.

Each case SIGKILLs the process at the n-th pass of one write point (``LVSPC_FAULT``, lvspc_core/harness/faults.py),
checks what the kill left (the records of every episode the state covers, at most one more), resumes, and
compares with an uninterrupted run of the same seed byte for byte.
"""

from __future__ import annotations

import json
import signal
from collections import Counter
from pathlib import Path

import pytest
import torch

from _kill import (
    PATIENCE_S,
    KilledHere,
    assert_every_episode_once,
    assert_records_cover_the_state,
    driver,
    episodes_on_disk,
    kill_here,
    rerun_sweep_completes_every_episode_once,
    sweep_driver,
    sweep_runs,
)
from _toy_run import toy_config, toy_registry, toy_sweep_spec
from lvspc_core import cli
from lvspc_core.harness import faults
from lvspc_core.harness.faults import WRITE_POINTS, FaultSpecError, parse_fault
from lvspc_core.harness.results import RunDirectory
from lvspc_core.harness.runner import run
from lvspc_core.harness.sweep import plan, run_status

EPISODES = 3
#: episode 2 is recorded (frames) and evaluated (eval_every 2), so every write point is passed in it
RUN = {"episodes": EPISODES, "record_episodes": [2]}


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def reference(cache: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The uninterrupted run (it also fills the perception cache)."""
    out = tmp_path_factory.mktemp("reference") / "run"
    run(toy_config(cache, **RUN), out, toy_registry(), progress=False)
    return out


def _driver_args(out: Path, cache: Path) -> list[str]:
    return [str(out), str(cache), f"--episodes={EPISODES}", "--record=2"]


#: (write point, pass): each kills episode 2 (or the run's start / end) right after that write.
RUN_KILLS = [
    ("config", 1),  # before perception: nothing to resume from
    ("frames", 1),  # episode 2's frames, before its records
    ("metrics", 2),  # episode 2's metrics, before its state
    ("evaluations", 2),
    ("timings", 2),
    ("plot", 2),
    ("state", 2),  # episode 2 committed
    ("state", 3),  # the last episode committed, no summary yet (the kill that used to lose episode 3)
    ("summary", 1),
]


@pytest.mark.parametrize(("point", "n"), RUN_KILLS, ids=[f"{p}-{n}" for p, n in RUN_KILLS])
def test_a_run_killed_at_a_write_point_resumes_with_every_episode_once(point: str, n: int, cache: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = driver(_driver_args(out, cache), fault=f"kill:{point}:{n}")
    proc.wait(timeout=PATIENCE_S)
    assert proc.returncode == -signal.SIGKILL, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
    assert_records_cover_the_state(out)

    summary = run(toy_config(cache, **RUN), out, toy_registry(), resume=True, progress=False)
    assert summary["episodes"] == EPISODES
    assert_every_episode_once(out, EPISODES)
    for name in ("metrics.jsonl", "evaluations.jsonl"):  # the resumed run is the uninterrupted one
        assert (out / name).read_bytes() == (reference / name).read_bytes(), name
    assert (out / "episodes" / "episode-0002.npz").exists()


def test_a_resume_first_drops_the_records_its_state_does_not_cover(cache: Path, reference: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Killed between episode 2's records and its state, then again at the resume's first write: the resume has
    already cut the records back to what the state covers (episode 1), before it runs episode 2 again."""
    monkeypatch.setattr(faults, "act", kill_here)
    out = tmp_path / "run"
    for fault, left in (("kill:metrics:2", [1, 2]), ("kill:plot:1", [1])):
        monkeypatch.setattr(faults, "_passes", Counter())
        monkeypatch.setenv(faults.ENV, fault)
        with pytest.raises(KilledHere):
            run(toy_config(cache, **RUN), out, toy_registry(), resume=(out / "config.json").exists(), progress=False)
        assert (episodes_on_disk(out), RunDirectory(out).completed_episodes()) == (left, 1), fault
    monkeypatch.delenv(faults.ENV)
    run(toy_config(cache, **RUN), out, toy_registry(), resume=True, progress=False)
    assert (out / "metrics.jsonl").read_bytes() == (reference / "metrics.jsonl").read_bytes()


def test_a_sweep_reads_done_from_the_state_not_the_summary(cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (planned,) = plan(toy_sweep_spec(cache, variants=["no-gp"], seeds="0", run={"episodes": 2}), tmp_path / "sweep")
    monkeypatch.setattr(faults, "act", kill_here)
    monkeypatch.setattr(faults, "_passes", Counter())
    monkeypatch.setenv(faults.ENV, "kill:state:1")
    with pytest.raises(KilledHere):
        run(planned.config, planned.out, toy_registry(), progress=False)
    (planned.out / "summary.json").write_text(json.dumps({"episodes": 2}))  # claims more than the state covers
    assert run_status(planned) == "partial"


#: (write point, pass) in the sweep driver: 2 runs of 3 episodes on one pool worker, so the worker passes each
#: run point twice as often as one run does; ``sweep`` points are the parent's.
SWEEP_KILLS = [
    ("sweep", 2),  # the parent, after the first run's outcome: the second run was already queued to the worker
    ("state", 3),  # the worker, at the first run's last state (before its summary)
    ("metrics", 5),  # the worker, at the second run's second episode, before its state
]


@pytest.mark.parametrize(("point", "n"), SWEEP_KILLS, ids=[f"{p}-{n}" for p, n in SWEEP_KILLS])
def test_a_sweep_killed_at_a_write_point_reruns_with_every_episode_once(point: str, n: int, cache: Path, reference: Path, tmp_path: Path) -> None:
    out = tmp_path / "sweep"
    with sweep_driver(out, cache, fault=f"kill:{point}:{n}") as proc:
        proc.wait(timeout=PATIENCE_S)
        # a killed worker breaks the pool and the parent reports the runs failed; a killed parent just dies
        assert proc.returncode == (-signal.SIGKILL if point == "sweep" else 0), proc.stderr.read().decode()[-2000:] if proc.stderr else ""
    if point != "sweep":
        assert "failed" in {r["status"] for r in json.loads((out / "sweep.json").read_text())["runs"]}
    rerun_sweep_completes_every_episode_once(out, cache)
    assert (sweep_runs(out, cache)[0].out / "metrics.jsonl").exists()


def test_every_write_point_is_tested_and_a_bad_fault_is_one_line(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    assert {p for p, _ in RUN_KILLS + SWEEP_KILLS} == set(WRITE_POINTS) - {"pretrain"}  # pretrain: tests/test_baseline_harness.py
    assert parse_fault("stop:metrics:4").count == 4
    for bad in ("kill:metrics", "kill:nowhere:1", "explode:state:1", "kill:state:0", "kill:state:x"):
        with pytest.raises(FaultSpecError, match="ACTION:POINT:N"):
            parse_fault(bad)
    monkeypatch.setenv("LVSPC_FAULT", "kill:state")
    assert cli.main(["sweep", "--preset", "smoke", "--seeds", "0", "--out", str(tmp_path / "sweep")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "LVSPC_FAULT='kill:state'" in err
    with pytest.raises(FaultSpecError):
        run(toy_config(tmp_path / "cache"), tmp_path / "run", toy_registry(), progress=False)
    assert not (tmp_path / "sweep").exists() and not (tmp_path / "run").exists()  # refused before anything was written
