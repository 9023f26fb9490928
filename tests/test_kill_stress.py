"""Stress: a sweep SIGKILLed at random moments, its parent alone or its whole process group, beside two busy
loops; every rerun must record every episode exactly once.

The default suite kills once of each kind; the long run (30 of each, about an hour on 2 shared cores) is
marked ``stress`` and deselected by default::

    ./dev test tests/test_kill_stress.py -m stress -s    # LVSPC_STRESS_ITERATIONS=N to change 30
"""

from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
import traceback
from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from _kill import PATIENCE_S, episodes_on_disk, lock_holder, rerun_sweep_completes_every_episode_once, sweep_driver, sweep_runs, wait_for

CASES = ("parent", "group")
ITERATIONS = int(os.environ.get("LVSPC_STRESS_ITERATIONS", "30"))


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.set_num_threads(1)
    return tmp_path_factory.mktemp("cache")


@pytest.fixture
def cpu_hog() -> Iterator[None]:
    """Two busy loops for the test's duration: the load under which the kill test once lost an episode."""
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(2)]
    try:
        yield
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()


def _kill_at_random(out: Path, cache: Path, case: str, rng: random.Random) -> None:
    """Start the sweep, wait until its first run has ``k`` episodes on disk (k random in 0..2), wait a random
    fraction of a second more, and SIGKILL the parent (``case="parent"``) or the whole group (``"group"``)."""
    first = sweep_runs(out, cache)[0].out
    episodes, jitter = rng.randint(0, 2), rng.uniform(0.0, 0.5)
    with sweep_driver(out, cache) as proc:
        wait_for(lambda: lock_holder(first) is not None and len(episodes_on_disk(first)) >= episodes, f"{episodes} episodes on disk", proc)
        time.sleep(jitter)  # randomises the kill point (not a wait for anything)
        if case == "parent":
            proc.send_signal(signal.SIGKILL)
        else:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.wait(timeout=PATIENCE_S)
    rerun_sweep_completes_every_episode_once(out, cache)


def _stress(iterations: int, cache: Path, tmp_path: Path) -> None:
    failures: dict[str, list[str]] = {case: [] for case in CASES}
    for i in range(iterations):
        for case in CASES:
            outcome = "nothing lost"
            try:
                _kill_at_random(tmp_path / f"{case}-{i}", cache, case, random.Random(f"{case}-{i}"))
            except AssertionError:
                failures[case].append(f"iteration {i}: {traceback.format_exc(limit=-3)}")
                outcome = "FAILED"
            print(f"kill the {case}, iteration {i + 1}/{iterations}: {outcome}", flush=True)
    counts = ", ".join(f"kill the {case}: {iterations - len(failures[case])}/{iterations} lost nothing" for case in CASES)
    print(f"\nstress under 2 busy loops: {counts}")
    assert not any(failures.values()), failures


def test_a_random_kill_of_each_kind_under_load_loses_nothing(cpu_hog: None, cache: Path, tmp_path: Path) -> None:
    _stress(1, cache, tmp_path)


@pytest.mark.stress
def test_many_random_kills_under_load_lose_nothing(cpu_hog: None, cache: Path, tmp_path: Path) -> None:
    _stress(ITERATIONS, cache, tmp_path)
