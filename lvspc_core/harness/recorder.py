"""What a run records besides the algorithm itself: metrics, evaluations, timings, frames, checkpoints, resume.

Kept apart from lvspc_core/algorithm.py so that Algorithm 1 reads in the paper's words, as mbrl-lib hands its
loggers to the algorithm. The recorder knows no learner: what it records is handed to it as values
(:class:`EpisodeRecord`, evaluation rows, the learner's state), so LVSPC and the baselines share it. Every file
goes through :class:`~lvspc_core.harness.results.RunDirectory` (atomic writes, safe formats). After each training
episode the learner's whole state (for LVSPC: ρ, the GP, D), the RNG states and the records are checkpointed,
so a resumed run continues after the last completed episode and every episode appears once.
Wall-clock figures go to ``timings.jsonl`` and the summary only, so ``metrics.jsonl`` is reproducible for a seed.

The saved state is the single source of truth for which episodes are done (:func:`commit_episode`): it is
written *after* the record files it covers, so a kill can never leave a state whose episode is missing from
``metrics.jsonl``; and a resume rewrites the record files from the state, dropping the lines of an episode
the state does not cover (one whose records were written when the kill came before its state).
"""

from __future__ import annotations

import contextlib
import math
import random
import time
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.contracts.safe_io import ArtifactError
from lvspc_core.harness.faults import write_point
from lvspc_core.harness.live_view import LiveView
from lvspc_core.harness.results import RunDirectory, RunError, atomic_write_json, plot_success


def seed_globals(seed: int) -> None:
    """Seed the global RNGs a library might draw from (the controller's own generator is separate)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def global_rng_state() -> dict[str, Any]:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def set_global_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def write_records(rundir: RunDirectory, records: Mapping[str, Sequence[Mapping[str, Any]]], title: str) -> list[Path]:
    """Rewrite each ``NAME.jsonl`` of ``records`` (name → rows) whole, then the success plot of ``evaluations``;
    returns the files whose content changed (on resume: the ones a kill or an edit had left different)."""
    changed = []
    for name, rows in records.items():
        path = rundir.root / f"{name}.jsonl"
        if rundir.write_lines(path, rows):
            changed.append(path)
        write_point(name)
    plot_success(list(records["evaluations"]), rundir.plot, title)
    write_point("plot")
    return changed


def commit_episode(
    rundir: RunDirectory,
    records: Mapping[str, Sequence[Mapping[str, Any]]],
    title: str,
    state: Mapping[str, Any],
    live: LiveView | None = None,
) -> None:
    """Save an episode: its records first, then the state that covers them (the commit).

    A kill before the state leaves the previous state and records of an episode it does not cover (resume drops
    them); a kill after it leaves a state whose every episode is on disk. The other order lost an episode: a kill
    between the two left the state one episode ahead of ``metrics.jsonl``, and a resume with no episode left to
    run wrote the summary without ever rewriting the records.
    """
    write_records(rundir, records, title)
    rundir.save_state(state)
    write_point("state")
    if live is not None:  # a view of what is now committed (lvspc_core/harness/live_view.py)
        live.write(records["metrics"], records["evaluations"])


@dataclass
class RunRecorder:
    """The records of one run, in memory and in its run directory.

    ``stages`` name the run's timing totals (``perception`` → ``timings["perception_s"]``); ``streams`` name
    record files besides metrics, evaluations and timings (a baseline's ``pretrain``).
    """

    rundir: RunDirectory
    title: str
    stages: Sequence[str]
    log: Callable[[str], None]
    streams: Sequence[str] = ()
    live: LiveView | None = None  # the TensorBoard view of what is committed (None: none)
    metrics: list[dict[str, Any]] = field(default_factory=list)
    evaluations: list[dict[str, Any]] = field(default_factory=list)
    episode_timings: list[dict[str, Any]] = field(default_factory=list)
    extra: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    timings: dict[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.timings = {f"{stage}_s": 0.0 for stage in self.stages}
        self.extra = {name: [] for name in self.streams}

    @contextlib.contextmanager
    def timed(self, stage: str) -> Iterator[None]:
        """Add the block's wall time to ``timings[stage + "_s"]``."""
        tick = time.perf_counter()
        try:
            yield
        finally:
            self.timings[f"{stage}_s"] += time.perf_counter() - tick

    def resume(self, load_state: Callable[[Mapping[str, Any]], None], learner_keys: Collection[str]) -> int:
        """Restore the learner (``load_state`` gets the whole saved state), the RNGs and the records from the last
        checkpoint; returns the next training episode.

        The records are rewritten from the state, which is the source of truth: the rows of an episode killed
        before its state go, and a damaged or edited copy is rebuilt (and said so)."""
        state = self.rundir.load_state({"episode", "rng", "metrics", *learner_keys, *self.streams})
        if state is not None:
            try:  # validated before the first episode: a poisoned state would fail every episode and still "finish"
                load_state(state)
            except (ValueError, KeyError, TypeError, RuntimeError) as exc:
                raise ArtifactError(f"{self.rundir.state}: {exc}; {self.rundir.rerun_hint}") from None
            set_global_rng_state(state["rng"])
            self.metrics = list(state["metrics"])
            self.evaluations = list(state["evaluations"])
            self.timings = dict(state["timings"])
            self.episode_timings = list(state["episode_timings"])
            self.extra = {name: list(state[name]) for name in self.streams}
            self.log(f"resuming {self.rundir.root} after episode {state['episode']}")
        rebuilt = write_records(self.rundir, self._records(), self.title)
        if state is None:
            return 1
        if rebuilt:
            self.log(f"rebuilt {', '.join(p.name for p in rebuilt)} from {self.rundir.state.name}")
        return int(state["episode"]) + 1

    def record_evaluation(self, episode: int, result: Mapping[str, Any], seconds: float) -> None:
        """The evaluation after training episode ``episode`` (0: before the first); ``result`` holds at least
        ``success_rate`` and the per-task ``tasks``. It is kept with ``env_steps``, the training env steps
        before it, the x axis RL papers plot their returns against."""
        self.timings["evaluation_s"] += seconds
        if self.episode_timings and self.episode_timings[-1]["episode"] == episode:
            self.episode_timings[-1]["evaluation_s"] = seconds
        self.evaluations.append({"episode": episode, "env_steps": self.env_steps(), **result})
        when = "before training" if episode == 0 else f"after {episode} episodes"
        score = f", mean return {result['mean_return']:.1f}" if "mean_return" in result else ""
        self.log(f"evaluation {when}: success {result['success_rate']:.0%}{score} on {len(result['tasks'])} test tasks")

    def record_episode(self, episode: int, record: EpisodeRecord) -> None:
        """One training episode's metrics row and timings (and its frames, if recorded)."""
        if record.video is not None:
            self.rundir.save_episode(episode, *record.video)
            write_point("frames")
        for key, seconds in record.totals.items():
            self.timings[key] += seconds
        self.metrics.append({"episode": episode, **record.metrics})
        self.episode_timings.append({"episode": episode, **record.timings})
        self.log(record.message)

    def record_row(self, stream: str, row: dict[str, Any], totals: Mapping[str, float], message: str) -> None:
        """A row of one of the run's other ``streams`` (a baseline's pre-training episode) and its seconds."""
        for key, seconds in totals.items():
            self.timings[key] += seconds
        self.extra[stream].append(row)
        self.log(message)

    def commit(self, episode: int, learner_state: Mapping[str, Any]) -> None:
        """Commit ``episode``: the human-readable records, then the state covering them (all atomic)."""
        state = {
            "episode": episode,
            **learner_state,
            "rng": global_rng_state(),
            "metrics": self.metrics,
            "evaluations": self.evaluations,
            "timings": self.timings,
            "episode_timings": self.episode_timings,
            **self.extra,
        }
        try:
            commit_episode(self.rundir, self._records(), self.title, state, self.live)
        except TypeError as exc:  # only a plugin's state can hold what save_tree refuses
            raise RunError(f"{self.title}: the learner's state cannot be saved: {exc}") from None

    def env_steps(self) -> int:
        """Training env steps so far."""
        return sum(int(m["steps"]) for m in self.metrics)

    def evaluation_scores(self) -> list[dict[str, Any]]:
        """Each evaluation's scores without its per-task outcomes: what summary.json keeps."""
        return [{k: e[k] for k in ("episode", "env_steps", "success_rate", "mean_return") if k in e} for e in self.evaluations]

    def training_success_rate(self) -> float:
        return (sum(m["success"] for m in self.metrics) / len(self.metrics)) if self.metrics else math.nan

    def write_summary(self, summary: Mapping[str, Any]) -> dict[str, Any]:
        atomic_write_json(self.rundir.summary, dict(summary))
        write_point("summary")
        return dict(summary)

    def _records(self) -> dict[str, list[dict[str, Any]]]:
        return {"metrics": self.metrics, "evaluations": self.evaluations, "timings": self.episode_timings, **self.extra}
