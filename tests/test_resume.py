"""Resume: a run killed with SIGKILL mid-episode continues from its last checkpoint, every episode once."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from _toy_run import REGISTRY_FACTORY, TESTS_DIR, read_lines, toy_config, toy_registry
from lvspc_core.harness.results import RunBusyError, RunDirectory
from lvspc_core.harness.runner import RunError, run

EPISODES = 4


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


def _driver(out: Path, cache: Path, *extra: str) -> subprocess.Popen[bytes]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.pathsep.join([str(TESTS_DIR), os.environ.get("PYTHONPATH", "")])}
    cmd = [sys.executable, str(TESTS_DIR / "_toy_run.py"), str(out), str(cache), f"--episodes={EPISODES}", *extra]
    return subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


def test_sigkill_mid_episode_then_resume_gives_every_episode_once(tmp_path: Path, cache: Path) -> None:
    registry = toy_registry()
    reference = tmp_path / "reference"
    run(toy_config(cache, episodes=EPISODES), reference, registry, progress=False)  # also fills the cache

    out = tmp_path / "killed"
    proc = _driver(out, cache)
    metrics = out / "metrics.jsonl"
    deadline = time.monotonic() + 240
    while not (metrics.exists() and len(read_lines(metrics)) >= 1):
        assert proc.poll() is None, f"the driver exited early: {proc.stderr.read().decode()[-2000:] if proc.stderr else ''}"
        assert time.monotonic() < deadline, "no episode finished in time"
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    done = len(read_lines(metrics))
    assert 1 <= done < EPISODES, "the kill must land before the run's end"
    assert not (out / "summary.json").exists()

    summary = run(toy_config(cache, episodes=EPISODES), out, registry, resume=True, progress=False)
    rows = read_lines(metrics)
    assert [m["episode"] for m in rows] == list(range(1, EPISODES + 1))
    assert summary["episodes"] == EPISODES
    assert [t["episode"] for t in read_lines(out / "timings.jsonl")] == list(range(1, EPISODES + 1))
    # the checkpoint carries every RNG and the learned state: the resumed run is the uninterrupted one
    assert metrics.read_bytes() == (reference / "metrics.jsonl").read_bytes()
    assert (out / "evaluations.jsonl").read_bytes() == (reference / "evaluations.jsonl").read_bytes()


def test_resume_of_a_finished_run_changes_nothing_and_a_plain_rerun_is_refused(tmp_path: Path, cache: Path) -> None:
    out = tmp_path / "run"
    registry = toy_registry()
    run(toy_config(cache, episodes=1, eval_tasks=1), out, registry, progress=False)
    before = (out / "metrics.jsonl").read_bytes()
    summary = run(toy_config(cache, episodes=1, eval_tasks=1), out, registry, resume=True, progress=False)
    assert summary["episodes"] == 1 and (out / "metrics.jsonl").read_bytes() == before
    with pytest.raises(RunError, match="--resume"):
        run(toy_config(cache, episodes=1, eval_tasks=1), out, registry, progress=False)
    with pytest.raises(RunError, match="no config.json"):
        run(toy_config(cache), tmp_path / "nothing", registry, resume=True, progress=False)


def test_a_resumed_sweep_run_uses_the_new_resume_free_values_and_refuses_others(
    tmp_path: Path, cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A sweep rerun with, say, a perception_checkpoint resumes its stopped runs *with* it (they used to
    reload their stored config whole and train an ensemble the sweep had been told not to)."""
    from lvspc_core import algorithm
    from lvspc_core.config import config_to_dict
    from lvspc_core.harness import runner
    from lvspc_core.harness.sweep import execute_run

    out = tmp_path / "run"
    config = toy_config(cache, episodes=2, eval_tasks=1)
    original = algorithm.Controller.learn

    def interrupted(self: algorithm.Controller, data: list, progress: bool = False) -> dict:
        if len(data) == 2:
            raise KeyboardInterrupt
        return original(self, data, progress)

    monkeypatch.setattr(algorithm.Controller, "learn", interrupted)
    with pytest.raises(KeyboardInterrupt):
        run(config, out, toy_registry(), progress=False)
    monkeypatch.undo()
    checkpoint = next(cache.glob("perception/*/ensemble.safetensors"))
    planned = {**config_to_dict(config), "record_episodes": [2], "perception_checkpoint": str(checkpoint)}
    summary = execute_run(planned, str(out), resume=True, registry_factory=REGISTRY_FACTORY)
    assert summary["episodes"] == 2
    assert (out / "episodes" / "episode-0002.npz").exists()
    stored = json.loads((out / "config.json").read_text())
    assert stored["perception_checkpoint"] == str(checkpoint) and stored["record_episodes"] == [2]
    with pytest.raises(RunError, match=r"the run was made with seed=0 \(asked: 3\)"):
        run(config, out, toy_registry(), resume=True, progress=False, resume_overrides={"seed": 3})


def test_a_run_held_by_a_live_process_is_not_entered(tmp_path: Path, cache: Path) -> None:
    rundir = RunDirectory(tmp_path / "run")
    with rundir.lock():
        assert f"pid {os.getpid()}" in rundir.lock_file.read_text()
        with pytest.raises(RunBusyError, match=f"pid {os.getpid()}"):
            run(toy_config(cache), rundir.root, toy_registry(), progress=False)
    with rundir.lock():  # released on exit
        pass
