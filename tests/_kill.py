"""Killing toy runs and sweeps in subprocesses, and the one check that matters after: every episode exactly once.

Shared by the sweep, kill-point and stress tests. Waits are on observable conditions (a file, a process
state) with generous deadlines, never on a sleep that assumes the machine is fast.
"""

from __future__ import annotations

import contextlib
import copy
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

from _toy_run import REGISTRY_FACTORY, SWEEP_DRIVER_SPEC, TESTS_DIR, read_lines, toy_sweep_spec
from lvspc_core.harness.faults import ENV as FAULT_ENV
from lvspc_core.harness.faults import Fault
from lvspc_core.harness.results import RunDirectory
from lvspc_core.harness.sweep import PlannedRun, plan, run_status, run_sweep

#: Seconds a condition may take on a loaded machine before a wait gives up (a failure, not a flake).
PATIENCE_S = 300.0


class KilledHere(BaseException):
    """SIGKILL at a write point, in this process: nothing after the write happens (no except clause catches it)."""


def kill_here(fault: Fault) -> None:
    """Stands in for :func:`lvspc_core.harness.faults.act` where a test cannot spare a subprocess."""
    raise KilledHere(fault)


def wait_for(condition: Callable[[], bool], what: str, proc: subprocess.Popen[bytes] | None = None, timeout: float = PATIENCE_S) -> None:
    """Poll ``condition`` until it holds; fail naming ``what`` (with the process's stderr if it exited first)."""
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None and not condition():
            raise AssertionError(f"the driver exited ({proc.returncode}) before {what}: {_stderr(proc)}")
        if time.monotonic() > deadline:
            raise AssertionError(f"{what}: not within {timeout:.0f} s")
        time.sleep(0.02)


def _stderr(proc: subprocess.Popen[bytes]) -> str:
    return proc.stderr.read().decode()[-3000:] if proc.stderr else ""


def _state(pid: int) -> str | None:
    """The process's state letter from /proc (R, S, T, Z, ...), or None once it is gone."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rpartition(")")[2].split()[0]
    except (FileNotFoundError, ProcessLookupError):
        return None


def gone(pid: int) -> bool:
    """Exited: no such process, or a zombie (its files and locks are already released)."""
    return _state(pid) in (None, "Z", "X")


def stopped(pid: int) -> bool:
    return _state(pid) == "T"


def driver(args: list[str], fault: str | None = None) -> subprocess.Popen[bytes]:
    """``python tests/_toy_run.py ARGS`` in its own process group, with ``LVSPC_FAULT=fault`` if given."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])}
    env.pop(FAULT_ENV, None)
    if fault is not None:
        env[FAULT_ENV] = fault
    return subprocess.Popen([sys.executable, str(TESTS_DIR / "_toy_run.py"), *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)


def sweep_runs(out: Path, cache: Path) -> list[PlannedRun]:
    return plan(toy_sweep_spec(cache, **copy.deepcopy(SWEEP_DRIVER_SPEC)), out)


def lock_holder(run_dir: Path) -> int | None:
    """The pid written in the run's lock file by the process that runs it, once written."""
    with contextlib.suppress(FileNotFoundError, IndexError, ValueError):
        return int((run_dir / ".lock").read_text().split()[1])
    return None


@contextlib.contextmanager
def sweep_driver(out: Path, cache: Path, fault: str | None = None) -> Iterator[subprocess.Popen[bytes]]:
    """The 2-run toy sweep driver (:data:`_toy_run.SWEEP_DRIVER_SPEC`); its whole group is SIGKILLed on exit."""
    proc = driver(["--sweep", str(out), str(cache)], fault)
    try:
        yield proc
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)
        if proc.stderr:
            proc.stderr.close()


@contextlib.contextmanager
def sweep_stopped_after_its_first_records(out: Path, cache: Path) -> Iterator[tuple[subprocess.Popen[bytes], int]]:
    """The sweep driver, yielded with its pool worker SIGSTOPped right after writing the first run's first
    ``metrics.jsonl`` (before that episode's state): the test kills what it wants, then continues the worker."""
    first = sweep_runs(out, cache)[0].out
    with sweep_driver(out, cache, fault="stop:metrics:1") as proc:
        wait_for(lambda: (pid := lock_holder(first)) is not None and stopped(pid), "the worker stopped after its first records", proc)
        worker = lock_holder(first)
        assert worker is not None and worker != proc.pid
        yield proc, worker


def episodes_on_disk(run_dir: Path) -> list[int]:
    path = run_dir / "metrics.jsonl"
    return [m["episode"] for m in read_lines(path)] if path.exists() else []


def assert_records_cover_the_state(run_dir: Path) -> None:
    """What a kill may leave: the records of every episode the state covers, and at most the next one."""
    done = RunDirectory(run_dir).completed_episodes()
    on_disk = episodes_on_disk(run_dir)
    assert on_disk in (list(range(1, done + 1)), list(range(1, done + 2))), f"{run_dir}: state covers {done}, metrics {on_disk}"


def assert_every_episode_once(run_dir: Path, episodes: int) -> None:
    expected = list(range(1, episodes + 1))
    assert episodes_on_disk(run_dir) == expected, f"{run_dir}: metrics hold episodes {episodes_on_disk(run_dir)}"
    assert [t["episode"] for t in read_lines(run_dir / "timings.jsonl")] == expected
    assert RunDirectory(run_dir).completed_episodes() == episodes


def rerun_sweep_completes_every_episode_once(out: Path, cache: Path) -> None:
    """Once no process of the killed sweep runs any more: the same sweep again finishes every run, each episode once."""
    runs = sweep_runs(out, cache)
    for r in runs:
        assert_records_cover_the_state(r.out)
        holder = lock_holder(r.out)
        if holder is not None:
            wait_for(lambda: gone(holder), f"the killed sweep's worker {holder} is gone")
    spec = toy_sweep_spec(cache, **copy.deepcopy(SWEEP_DRIVER_SPEC))
    result = run_sweep(spec, out, registry_factory=REGISTRY_FACTORY, log=lambda _: None)
    assert result.ok and {o.status for o in result.outcomes} <= {"done", "skipped"}, [o.error for o in result.outcomes]
    for r in runs:
        assert run_status(r) == "done"
        assert_every_episode_once(r.out, SWEEP_DRIVER_SPEC["run"]["episodes"])
