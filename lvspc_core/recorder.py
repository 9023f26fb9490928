"""What a run records besides the algorithm itself: metrics, evaluations, timings, frames, checkpoints, resume.

Kept apart from lvspc_core/algorithm.py so that Algorithm 1 reads in the paper's words, as mbrl-lib hands its
loggers to the algorithm. Every file goes through :class:`~lvspc_core.results.RunDirectory` (atomic writes,
safe formats). After each training episode the whole learned state (ρ, the GP, D, RNG states, records) is
checkpointed, so a resumed run continues after the last completed episode and every episode appears once.
Wall-clock figures go to ``timings.jsonl`` and the summary only, so ``metrics.jsonl`` is reproducible for a seed.

The saved state is the single source of truth for which episodes are done (:func:`commit_episode`): it is
written *after* the record files it covers, so a kill can never leave a state whose episode is missing from
``metrics.jsonl``; and a resume rewrites the record files from the state, dropping the lines of an episode
the state does not cover (one whose records were written when the kill came before its state).
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import random
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.algorithm import Controller, EpisodeResult
from lvspc_core.config import RunConfig
from lvspc_core.faults import write_point
from lvspc_core.live_view import LiveView
from lvspc_core.results import RunDirectory, atomic_write_json, plot_success
from lvspc_core.safe_io import ArtifactError
from lvspc_core.trajectory import Trajectory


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
    if live is not None:  # a view of what is now committed (lvspc_core/live_view.py)
        live.write(records["metrics"], records["evaluations"])


class RunRecorder:
    """The records of one run, in memory and in its run directory."""

    def __init__(self, rundir: RunDirectory, config: RunConfig, log: Callable[[str], None]) -> None:
        self.rundir, self.config, self.log = rundir, config, log
        self.metrics: list[dict[str, Any]] = []
        self.evaluations: list[dict[str, Any]] = []
        self.timings: dict[str, float] = {"perception_s": 0.0, "rollout_s": 0.0, "sysid_s": 0.0, "gp_s": 0.0, "evaluation_s": 0.0}
        self.episode_timings: list[dict[str, Any]] = []
        self.live = LiveView(rundir.root, config.tensorboard)

    @contextlib.contextmanager
    def timed(self, stage: str) -> Iterator[None]:
        """Add the block's wall time to ``timings[stage + "_s"]``."""
        tick = time.perf_counter()
        try:
            yield
        finally:
            self.timings[f"{stage}_s"] += time.perf_counter() - tick

    def resume(self, controller: Controller) -> tuple[list[Trajectory], int]:
        """Restore the controller, the RNGs and the records from the last checkpoint: (D, the next episode).

        The records are rewritten from the state, which is the source of truth: the rows of an episode killed
        before its state go, and a damaged or edited copy is rebuilt (and said so)."""
        state = self.rundir.load_state()
        if state is not None:
            try:  # validated before the first episode: a poisoned state would fail every episode and still "finish"
                controller.load_state_dict(state["controller"])
            except (ValueError, KeyError, TypeError, RuntimeError) as exc:
                raise ArtifactError(f"{self.rundir.state}: {exc}; {self.rundir.rerun_hint}") from None
            set_global_rng_state(state["rng"])
            self.metrics = list(state["metrics"])
            self.evaluations = list(state["evaluations"])
            self.timings = dict(state["timings"])
            self.episode_timings = list(state["episode_timings"])
            self.log(f"resuming {self.rundir.root} after episode {state['episode']}")
        rebuilt = self._write_records()
        if state is None:
            return [], 1
        if rebuilt:
            self.log(f"rebuilt {', '.join(p.name for p in rebuilt)} from {self.rundir.state.name}")
        return [Trajectory.from_dict(t) for t in state["data"]], int(state["episode"]) + 1

    def evaluation(self, episode: int, result: Mapping[str, Any], seconds: float) -> None:
        self.timings["evaluation_s"] += seconds
        if self.episode_timings and self.episode_timings[-1]["episode"] == episode:
            self.episode_timings[-1]["evaluation_s"] = seconds
        self.evaluations.append({"episode": episode, **result})
        when = "before training" if episode == 0 else f"after {episode} episodes"
        self.log(f"evaluation {when}: success {result['success_rate']:.0%} on {len(result['tasks'])} test tasks")

    def episode(self, episode: int, result: EpisodeResult, stats: dict[str, Any], beta: float, controller: Controller) -> None:
        """One training episode's metrics row and timings (and its frames, if recorded)."""
        sysid_s, gp_s = stats.pop("sysid_time_s"), stats.pop("gp_time_s")
        if episode in self.config.record_episodes:
            self.rundir.save_episode(episode, result.frames, self._episode_meta(controller, result, episode, beta))
            write_point("frames")
        self.timings["rollout_s"] += result.wall_time_s
        self.timings["sysid_s"] += sysid_s
        self.timings["gp_s"] += gp_s
        self.metrics.append(
            {
                "episode": episode,
                "success": result.success,
                "steps": result.steps,
                "env_cost": result.env_cost,
                "events": result.events,
                "failure_reason": result.failure_reason,
                "beta": beta,
                "rho": controller.rho.tolist(),
                **stats,
            }
        )
        self.episode_timings.append(
            {"episode": episode, "rollout_s": result.wall_time_s, "control_step_s": result.step_time_s, "sysid_s": sysid_s, "gp_s": gp_s}
        )
        self.log(
            f"episode {episode:3d}: {'success' if result.success else 'fail   '} in {result.steps:3d} steps"
            f" ({result.failure_reason or 'goal'}), β={beta:.2f}, ρ={np.array2string(controller.rho, precision=3)}"
            f", {1000 * result.step_time_s:.0f} ms/step"
        )

    def checkpoint(self, episode: int, controller: Controller, data: list[Trajectory]) -> None:
        """Commit ``episode``: the human-readable records, then the learned state covering them (all atomic)."""
        state = {
            "episode": episode,
            "controller": controller.state_dict(),
            "rng": global_rng_state(),
            "data": [dataclasses.asdict(t) for t in data],  # arrays, stored as tensors (Trajectory.from_dict reads both)
            "metrics": self.metrics,
            "evaluations": self.evaluations,
            "timings": self.timings,
            "episode_timings": self.episode_timings,
        }
        commit_episode(self.rundir, self._records(), self._title(), state, self.live)

    def _records(self) -> dict[str, list[dict[str, Any]]]:
        return {"metrics": self.metrics, "evaluations": self.evaluations, "timings": self.episode_timings}

    def _write_records(self) -> list[Path]:
        return write_records(self.rundir, self._records(), self._title())

    def _title(self) -> str:
        c = self.config
        return f"{c.model}/{c.env} {c.variant} seed {c.seed}"

    def summary(self, controller: Controller, checkpoint: Path) -> dict[str, Any]:
        c = self.config
        summary = {
            "model": c.model,
            "env": c.env,
            "variant": c.variant,
            "seed": c.seed,
            "episodes": len(self.metrics),
            "evaluations": [{"episode": e["episode"], "success_rate": e["success_rate"]} for e in self.evaluations],
            "training_success_rate": (sum(m["success"] for m in self.metrics) / len(self.metrics)) if self.metrics else math.nan,
            "final_rho": controller.rho.tolist(),
            # The values a None in config.json resolved to (the task cost's), as this run used them.
            "beta_max": controller.beta_max,
            "mppi_temperature": controller.settings.mppi.temperature,
            "timings": self.timings,
            "perception_checkpoint": str(checkpoint),
        }
        atomic_write_json(self.rundir.summary, summary)
        write_point("summary")
        return summary

    def _episode_meta(self, controller: Controller, result: EpisodeResult, episode: int, beta: float) -> dict[str, Any]:
        """What a video needs besides the frames: names, the task, the outcome."""
        c, model = self.config, controller.model
        return {
            "model": c.model,
            "env": c.env,
            "variant": c.variant,
            "seed": c.seed,
            "episode": episode,
            "beta": beta,
            "state_names": list(model.state_names),
            "observation_dim": model.observation_dim,
            "control_names": list(model.control_names),
            "dt": model.dt,
            "task": result.task,
            "success": result.success,
            "steps": result.steps,
            "failure_reason": result.failure_reason,
        }
