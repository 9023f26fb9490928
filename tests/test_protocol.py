"""The protocol every learner is judged by, and Algorithm 1's one loop over any learner.

The loop is driven here by a counting learner with no model at all, so what it checks is the loop's own
order: an evaluation before the first episode and at the protocol's cadence, each episode recorded once,
committed after its records, and a resume continuing after the last committed episode.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pytest

from lvspc_core.algorithm import EpisodeResult, evaluate
from lvspc_core.contracts.protocol import (
    EpisodeRecord,
    beta_for_episode,
    episode_seed,
    evaluates_after,
    evaluation_seed,
    evaluation_tasks,
    outcome,
)
from lvspc_core.harness.loop import train
from lvspc_core.harness.recorder import RunRecorder
from lvspc_core.harness.results import RunDirectory, read_jsonl


def test_seeds_are_the_published_ones() -> None:
    assert [episode_seed(2, k) for k in (1, 2)] == [200_007, 200_008]
    assert [evaluation_seed(i) for i in (0, 9)] == [1_000_000, 1_000_009]


def test_evaluations_follow_every_nth_episode_and_the_last() -> None:
    assert [k for k in range(1, 8) if evaluates_after(k, 3, 7)] == [3, 6, 7]
    assert [k for k in range(1, 5) if evaluates_after(k, 1, 4)] == [1, 2, 3, 4]


def test_evaluation_tasks_are_the_first_n_or_all() -> None:
    tasks = [{"goal": g} for g in range(4)]
    assert evaluation_tasks(tasks, 2) == tasks[:2]
    assert evaluation_tasks(tasks, None) == tasks


def test_beta_rises_linearly_to_beta_max_over_the_ramp() -> None:
    assert [beta_for_episode(k, 2.0, 5) for k in (1, 2, 3, 5, 9)] == [0.0, 0.5, 1.0, 2.0, 2.0]
    assert beta_for_episode(1, 2.0, 1) == 2.0


@pytest.mark.parametrize(
    ("info", "terminated", "truncated", "expected"),
    [
        ({"goal_reached": True, "failed": True}, True, False, (True, None)),  # the goal wins over a failure
        ({"goal_reached": False, "failed": True, "failure_reason": "snag"}, True, False, (False, "snag")),
        ({"goal_reached": False, "failed": True}, False, False, (False, "failed")),
        ({"goal_reached": False, "failed": False}, False, True, (False, "time limit")),
        ({"goal_reached": False, "failed": False}, True, False, (False, "terminated by the environment")),
        ({"goal_reached": False, "failed": False}, False, False, None),
    ],
)
def test_the_outcome_rule(info: dict[str, Any], terminated: bool, truncated: bool, expected: Any) -> None:
    assert outcome(info, terminated, truncated) == expected


class CountingLearner:
    """Learns a count: its "skill" is the number of episodes learned from, its episode result the seed used."""

    state_keys = ("skill",)

    def __init__(self, seed: int) -> None:
        self.seed, self.skill, self.calls = seed, 0, []

    def episode(self, episode: int) -> int:
        self.calls.append(("episode", episode))
        return episode_seed(self.seed, episode)

    def learn(self, episode: int, result: int) -> EpisodeRecord:
        self.skill += 1
        return EpisodeRecord({"seed": result, "skill": self.skill, "steps": episode}, {"steps": 1}, {"work_s": 1.0}, f"episode {episode}")

    def evaluate(self, after: int) -> dict[str, Any]:
        self.calls.append(("evaluate", after))
        return {"success_rate": self.skill / 10, "tasks": []}

    def state(self) -> dict[str, Any]:
        return {"skill": self.skill}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.skill = int(state["skill"])


def _recorder(root: Path) -> RunRecorder:
    root.mkdir(parents=True, exist_ok=True)
    return RunRecorder(RunDirectory(root), "counting", ("work", "evaluation"), lambda _: None)


def test_the_loop_evaluates_records_and_commits_each_episode_once(tmp_path: Path) -> None:
    learner, recorder = CountingLearner(seed=1), _recorder(tmp_path)
    train(learner, recorder, 1, 5, 2, "counting", progress=False)
    assert learner.calls == [("evaluate", 0), ("episode", 1), ("episode", 2), ("evaluate", 2), ("episode", 3),
                             ("episode", 4), ("evaluate", 4), ("episode", 5), ("evaluate", 5)]  # fmt: skip
    metrics = read_jsonl(tmp_path / "metrics.jsonl")
    assert metrics == [{"episode": k, "seed": 100_003 + k, "skill": k, "steps": k} for k in range(1, 6)]
    evaluations = read_jsonl(tmp_path / "evaluations.jsonl")
    assert [(e["episode"], e["success_rate"]) for e in evaluations] == [(0, 0.0), (2, 0.2), (4, 0.4), (5, 0.5)]
    # each evaluation is kept with the training env steps before it (episode k took k steps)
    assert [e["env_steps"] for e in evaluations] == [0, 1 + 2, 1 + 2 + 3 + 4, 15]
    timings = read_jsonl(tmp_path / "timings.jsonl")
    assert [("evaluation_s" in t) for t in timings] == [False, True, False, True, True]
    assert recorder.timings["work_s"] == 5.0
    state = RunDirectory(tmp_path).load_state({"episode", "skill"})
    assert state is not None and (state["episode"], state["skill"]) == (5, 5)


def test_a_resumed_loop_continues_after_the_last_commit(tmp_path: Path) -> None:
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    train(CountingLearner(seed=1), _recorder(whole), 1, 5, 2, "counting", progress=False)
    train(CountingLearner(seed=1), _recorder(cut), 1, 3, 2, "counting", progress=False)
    learner, recorder = CountingLearner(seed=1), _recorder(cut)
    first = recorder.resume(learner.load_state, learner.state_keys)
    assert (first, learner.skill) == (4, 3)
    train(learner, recorder, first, 5, 2, "counting", progress=False)
    assert learner.calls == [("episode", 4), ("evaluate", 4), ("episode", 5), ("evaluate", 5)]
    assert read_jsonl(cut / "metrics.jsonl") == read_jsonl(whole / "metrics.jsonl")
    # the evaluation after episode 3 was the last one of the shorter run: it stays, as a resumed run keeps it
    assert [e["episode"] for e in read_jsonl(cut / "evaluations.jsonl")] == [0, 2, 3, 4, 5]


class FixedCostRunner:
    """Runs every test task as an episode of a known summed env cost (task i: cost 2i + 1) and seed."""

    def __init__(self) -> None:
        self.seeds: list[int] = []

    def episode(self, env: Any, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False) -> EpisodeResult[None]:
        self.seeds.append(seed)
        i = int(task["i"]) if task is not None else -1
        return EpisodeResult(None, i == 0, 3, 2.0 * i + 1.0, {}, None if i == 0 else "time limit", 0.0, 0.0)


def test_an_lvspc_evaluation_scores_success_and_the_envs_return_minus_its_summed_cost() -> None:
    runner = FixedCostRunner()
    result = evaluate(runner, env=None, tasks=[{"i": 0}, {"i": 1}, {"i": 2}], beta=0.5, max_steps=10)  # type: ignore[arg-type]
    assert runner.seeds == [evaluation_seed(i) for i in range(3)]
    assert result["success_rate"] == pytest.approx(1 / 3)
    assert [t["return"] for t in result["tasks"]] == [-1.0, -3.0, -5.0]
    assert result["mean_return"] == pytest.approx(-3.0)
