"""Shared by the benchmarks: bring a finished run's controller back, to evaluate it under other settings, and
record the env's info beside each decision."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.config import RunConfig
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.perception.ensemble import Ensemble, load_ensemble
from lvspc_core.plugins import load_plugins
from lvspc_core.results import RunDirectory
from lvspc_core.runner import Controller
from lvspc_core.specs import Pairing, SimpleModel
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory


class FinishedRun:
    """A run directory's stored configuration, summary, learned state (ρ, GP) and ensemble, on the CPU."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        rundir = RunDirectory(self.path)
        state = rundir.load_state()
        if state is None or not rundir.summary.exists():
            raise SystemExit(f"{self.path} is not a finished run (no state.pt or summary.json): finish it with `lvspc run --resume {self.path}`")
        self.config = rundir.load_config()
        self.summary: dict[str, Any] = json.loads(rundir.summary.read_text())
        self.state: dict[str, Any] = state
        self.pairing: Pairing = load_plugins().pairing(self.config.model, self.config.env)
        self.ensemble: Ensemble = load_ensemble(
            Path(self.summary["perception_checkpoint"]), self.pairing.model, self.pairing.renderer.image_spec, torch.device("cpu")
        )

    @property
    def has_gp(self) -> bool:
        return self.state["controller"]["gp"] is not None

    def controller(self, seed: int, config: RunConfig | None = None, ensemble: Any = None) -> Controller:
        """The run's final controller (ρ, GP) with its sampling seeded by ``seed``, under ``config`` (default:
        the stored one) and ``ensemble`` (default: the run's; anything with ``predict`` will do)."""
        config = (config or self.config).model_copy(update={"seed": seed})
        controller = Controller(self.pairing, config, ensemble or self.ensemble, torch.device("cpu"), torch.float32)
        controller.load_state_dict({**self.state["controller"], "generator": torch.Generator().manual_seed(seed).get_state()})
        return controller


def stored_data(state: dict[str, Any]) -> list[Trajectory]:
    """The episodes D of a run's stored state."""
    return [Trajectory.from_dict(d) if isinstance(d, dict) else d for d in state["data"]]


def learned_dynamics(model: SimpleModel, state: dict[str, Any]) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The simple model's dynamics at the run's final ρ, in float64 (as the GP fits run)."""
    dyn = SymbolicDynamics.from_model(model)
    rho = torch.as_tensor(np.asarray(state["controller"]["rho"]), dtype=torch.float64)
    return lambda z, u: dyn(z, u, rho)


def fit_gp(model: SimpleModel, config: RunConfig, dynamics: Any, data: list[Trajectory], objective: str, seed: int) -> TransitionGP:
    """A transition GP fitted afresh (float64, CPU) on ``data`` with ``objective``, the other settings ``config``'s."""
    gp = TransitionGP.create(
        model.state_dim, model.control_dim, config.gp.model_copy(update={"objective": objective}),
        free_mean=config.variant == "gp-mean", device=torch.device("cpu"), dtype=torch.float64,
    )
    gp.fit(data, dynamics, config.filter, model.unobserved_initial_std, torch.Generator().manual_seed(seed))
    return gp


class Observed:
    """Keeps the env's info of every reset and step, so each decision pairs with the true state it acted on."""

    def __init__(self, env: Any) -> None:
        self.env = env
        self.infos: list[dict[str, Any]] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    def reset(self, **kwargs: Any) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.infos = [info]
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.infos.append(info)
        return obs, reward, terminated, truncated, info
