"""The experimental protocol every learner is judged by, LVSPC and the baselines alike, so that they compare
like for like: which seed resets each episode, which test tasks an evaluation runs and when, what ends an
episode and how, and how β rises over the training episodes.

Pure functions of plain values: nothing here imports the rest of lvspc.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, TypeVar

T = TypeVar("T")


def episode_seed(run_seed: int, episode: int) -> int:
    """The env's reset seed of training episode ``episode`` of a run."""
    return run_seed * 100_003 + episode


def evaluation_seed(task_index: int) -> int:
    """Evaluations use the same reset seed per test task in every run, so runs compare like for like."""
    return 1_000_000 + task_index


def evaluation_tasks(tasks: Sequence[T], eval_tasks: int | None) -> list[T]:
    """The test tasks an evaluation runs: the env's first ``eval_tasks`` (None: all of them)."""
    return list(tasks[:eval_tasks]) if eval_tasks else list(tasks)


def evaluates_after(episode: int, eval_every: int, episodes: int) -> bool:
    """Whether an evaluation follows training episode ``episode``: every ``eval_every`` episodes and after the
    last (the one before the first episode is the loop's, episode 0)."""
    return episode % eval_every == 0 or episode == episodes


def outcome(info: Mapping[str, Any], terminated: bool, truncated: bool) -> tuple[bool, str | None] | None:
    """The episode rule: None while the episode goes on, else (success, failure reason). The goal first, then
    a failure event, then the env's own end."""
    if info["goal_reached"]:
        return True, None
    if info["failed"]:
        return False, info.get("failure_reason") or "failed"
    if terminated or truncated:
        # Gymnasium: truncated = the env's own time limit; terminated without goal or failure = another end
        return False, "time limit" if truncated and not terminated else "terminated by the environment"
    return None


def beta_for_episode(episode: int, beta_max: float, ramp_episodes: int) -> float:
    """β for training episode ``episode`` (1-based): 0 at the first, β_max from episode ``ramp_episodes`` on."""
    if ramp_episodes <= 1:
        return beta_max
    return beta_max * min(1.0, max(0, episode - 1) / (ramp_episodes - 1))
