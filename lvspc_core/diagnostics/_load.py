"""A finished run folder read back for a diagnostic: its stored configuration, records and learned controller.

Everything comes through the public API: :class:`~lvspc_core.harness.results.RunDirectory` for the files (the learned
state through ``load_state``, never a raw ``torch.load``), the plugin registry for the (model, env) pairing, and
Algorithm 1's controller (lvspc_core/algorithm.py) with ``load_state_dict`` to restore ρ and the GP.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from collections.abc import Callable, Iterator, Sequence
from typing import TYPE_CHECKING, Any, TypeVar

import torch

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.algorithm import Controller
    from lvspc_core.config import RunConfig
    from lvspc_core.contracts.registry import Registry
    from lvspc_core.contracts.specs import Pairing
    from lvspc_core.perception.ensemble import Ensemble
    from lvspc_core.trajectory import Trajectory


class RunLoadError(ValueError):
    """A run folder a diagnostic cannot use; the message names the problem and the fix."""


@dataclass(eq=False)
class FinishedRun:
    """One finished run: what ``lvspc run`` wrote into ``path``, on the CPU."""

    path: Path
    config: RunConfig
    pairing: Pairing
    summary: dict[str, Any]
    metrics: list[dict[str, Any]]
    evaluations: list[dict[str, Any]]
    state: dict[str, Any] = field(repr=False)

    @property
    def has_gp(self) -> bool:
        return self.state["controller"]["gp"] is not None

    @property
    def max_steps(self) -> int:
        return self.config.max_steps or self.pairing.env.max_steps

    @property
    def beta_max(self) -> float:
        """The β the run ended at (the task cost's when the configuration left it unset)."""
        return float(self.summary["beta_max"])

    @property
    def priced_entries(self) -> tuple[int, ...]:
        """The state entries the run's cost prices σᶻ on: its spec's ``sigma_entries``, every entry when it names
        none. The spec declares them; the task cost its factory returns need not carry them."""
        entries = self.pairing.cost.sigma_entries
        return tuple(entries) if entries is not None else tuple(range(self.pairing.model.state_dim))

    @property
    def label(self) -> str:
        """``parent/name`` of the run folder: enough to tell a sweep's runs apart in a table."""
        return f"{self.path.parent.name}/{self.path.name}"

    @cached_property
    def ensemble(self) -> Ensemble:
        """The perception ensemble the run used (the checkpoint its summary names)."""
        from lvspc_core.perception.ensemble import load_ensemble

        checkpoint = Path(self.summary["perception_checkpoint"])
        if not checkpoint.exists():
            raise RunLoadError(
                f"{self.path}: its perception ensemble {checkpoint} is gone; retrain it with the run's settings "
                f"(`lvspc train --config ...`) at that path, or rerun the run"
            )
        return load_ensemble(checkpoint, self.pairing.model, self.pairing.renderer.image_spec, torch.device("cpu"))

    def data(self) -> list[Trajectory]:
        """The episodes D the run learned from."""
        from lvspc_core.trajectory import Trajectory

        return [Trajectory.from_dict(d) for d in self.state["data"]]

    def controller(self, seed: int, config: RunConfig | None = None, ensemble: Any = None) -> Controller:
        """The run's final controller (ρ, GP), its sampling seeded by ``seed``, under ``config`` (default: the
        stored one) and ``ensemble`` (default: the run's; anything with ``predict`` will do)."""
        from lvspc_core.algorithm import Controller
        from lvspc_core.harness.runner import controller_settings

        config = (config or self.config).model_copy(update={"seed": seed})
        settings = controller_settings(config, self.pairing)
        controller = Controller(self.pairing, ensemble or self.ensemble, settings, torch.device("cpu"), torch.float32)
        generator = torch.Generator().manual_seed(seed).get_state()
        controller.load_state_dict({**self.state["controller"], "generator": generator})
        return controller


def load_run(run_dir: Path, registry: Registry | None = None) -> FinishedRun:
    """Read a finished run folder; :class:`RunLoadError` when it is not one or its plugins are missing."""
    from lvspc_core.contracts.registry import LookupFailed, load_plugins
    from lvspc_core.harness.results import RunDirectory, read_jsonl

    path = Path(run_dir)
    rundir = RunDirectory(path)
    if not rundir.exists():
        raise RunLoadError(f"{path} holds no run (no config.json): pass a folder written by `lvspc run`")
    if rundir.load_config().switch_models:
        raise RunLoadError(f"{path} switches between simple models (switch_models): the diagnostics replay single-model runs only")
    from lvspc_core.algorithm import STATE_KEYS

    state = rundir.load_state(STATE_KEYS)
    if state is None or not rundir.summary.exists():
        raise RunLoadError(f"{path} is not a finished run (no state or summary.json): finish it with `lvspc run --resume {path}`")
    config = rundir.load_config()
    registry = registry if registry is not None else load_plugins()
    try:
        pairing = registry.pairing(config.model, config.env, config.cost)
    except LookupFailed as exc:
        raise RunLoadError(f"{path}: {exc}") from None
    return FinishedRun(
        path=path,
        config=config,
        pairing=pairing,
        summary=json.loads(rundir.summary.read_text()),
        metrics=read_jsonl(rundir.metrics),
        evaluations=read_jsonl(rundir.evaluations),
        state=dict(state),
    )


class Observed:
    """An env wrapper keeping the info of every reset and step, so each decision pairs with the info of the
    observation it read: ``infos[t]`` came with the frame of decision ``t`` (``infos[0]`` is the reset's)."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.infos: list[dict[str, Any]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.infos = [info]
        return obs, info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.infos.append(info)
        return obs, reward, terminated, truncated, info


R = TypeVar("R")


def each_run(paths: Sequence[Path], measure: Callable[[FinishedRun], R]) -> Iterator[tuple[FinishedRun, R]]:
    """Each finished run with its ``measure``; a ValueError the measure raises becomes one line naming the run."""
    for path in paths:
        finished = load_run(path)
        try:
            yield finished, measure(finished)
        except ValueError as exc:
            raise RunLoadError(f"{finished.path}: {exc}") from None
