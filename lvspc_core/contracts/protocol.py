"""The experimental protocol every learner is judged by, LVSPC and the baselines alike, so that they compare
like for like: which seed resets each episode, which test tasks an evaluation runs and when, what ends an
episode and how, and how β rises over the training episodes.

Pure functions of plain values: nothing here imports the rest of lvspc.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, TypeVar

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


@dataclass(frozen=True)
class EpisodeRecord:
    """One training episode as a learner hands it to the recorder."""

    metrics: dict[str, Any]  # its metrics.jsonl row, after "episode"; "steps" (env steps) among its keys
    timings: dict[str, Any]  # its timings.jsonl row, after "episode"
    totals: dict[str, float]  # seconds added to the run's timings, by stage key ("rollout_s", ...)
    message: str  # the progress line
    video: tuple[list[dict[str, Any]], dict[str, Any]] | None = None  # (frames, meta) of a recorded episode


R = TypeVar("R")


class Learner(Protocol[R]):
    """What Algorithm 1's loop needs of a learner: LVSPC (:class:`LvspcLearner`) and the RL baselines alike."""

    #: The keys :meth:`state` returns (a saved state without them is not this learner's).
    state_keys: tuple[str, ...]

    def episode(self, episode: int) -> R:
        """Training episode ``episode`` (1-based), reset with the protocol's seed for it."""
        ...

    def learn(self, episode: int, result: R) -> EpisodeRecord:
        """Learn from the episode just run; what the recorder keeps of both."""
        ...

    def evaluate(self, after: int) -> dict[str, Any]:
        """Evaluate on the fixed test tasks, learning nothing: ``success_rate`` and the per-task ``tasks``."""
        ...

    def state(self) -> dict[str, Any]: ...

    def load_state(self, state: Mapping[str, Any]) -> None:
        """Restore :meth:`state` (given the whole saved state); ValueError for one a run could not have written."""
        ...
