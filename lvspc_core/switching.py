"""Online switching between simple models: each decision is made with the model whose ensemble is most confident
on the current image — the paper's future work ("incorporate multiple simple models and create a way to decide
which is most appropriate"), measured in docs/results/switching.md.

Every model's ensemble sees every image and every model's GP-UKF tracks its own belief with the action applied,
so any of them can take the next decision; only the chosen one plans (MPPI), and it plans on from the plan of
the one that decided before it, so a switch does not throw the plan away. Each model keeps its own D, with a row
for every step whoever decided it, and learns from it after each episode as Algorithm 1 does (ρ, the GP).

Confidence is the mean of σʸ / (the label std of the model's training data) over the observed entries: the
``sigma_ratio`` of ``lvspc select`` (lvspc_core/harness/model_ranking.py) on one image. It has no units, so
models that observe different quantities compare; ties go to the model listed first. A model whose numbers go bad
(perception, filtering, or its control when it decides) leaves the episode and the others go on; the episode
fails, as it does for one model, only when none is left.
"""

from __future__ import annotations

import contextlib
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import asdict
from typing import Any

import numpy as np
import torch

from lvspc_core.algorithm import Action, Controller, EpisodeFailure, EpisodeResult, LvspcLearner, play
from lvspc_core.contracts.protocol import EpisodeRecord
from lvspc_core.contracts.specs import ComplexEnv
from lvspc_core.filtering.gpukf import Belief
from lvspc_core.trajectory import Trajectory


def confidence(var_y: torch.Tensor, label_std: torch.Tensor) -> float:
    """Mean σʸ / label std over the observed entries: lower is more confident."""
    return float(torch.mean(var_y.sqrt() / label_std))


class SwitchingController:
    """Several LVSPC controllers on one env, one of which decides at each step (the most confident)."""

    def __init__(self, controllers: Sequence[Controller]) -> None:
        names = [c.model.name for c in controllers]
        if len(names) < 2 or len(set(names)) != len(names):
            raise ValueError(f"switching needs two or more distinct simple models, got {names}")
        first = controllers[0]
        for c in controllers[1:]:
            same_controls = np.array_equal(c.model.control_lower, first.model.control_lower) and np.array_equal(
                c.model.control_upper, first.model.control_upper
            )
            if not same_controls or c.settings.mppi.horizon != first.settings.mppi.horizon:
                raise ValueError(
                    f"models {first.model.name!r} and {c.model.name!r} cannot hand decisions to each other: switching "
                    "needs the same control bounds and MPPI horizon"
                )
        self.controllers: dict[str, Controller] = dict(zip(names, controllers))
        self.label_std = {
            name: torch.as_tensor(np.asarray(c.ensemble.normaliser.std), dtype=c.dtype, device=c.device) for name, c in self.controllers.items()
        }
        self._deciding: str | None = None
        self._decisions: Counter[str] = Counter()
        self._dropped: dict[str, str] = {}

    @property
    def primary(self) -> Controller:
        """The model listed first: its cost's β_max sets the run's β schedule."""
        return next(iter(self.controllers.values()))

    @property
    def beta_max(self) -> float:
        return self.primary.beta_max

    def begin(self, task: Mapping[str, Any], beta: float) -> None:
        """Start every model's episode, each at the same fraction of its own cost's β_max."""
        fraction = beta / self.beta_max if self.beta_max > 0 else 0.0
        for c in self.controllers.values():
            c.begin(task, fraction * c.beta_max)
        self._deciding, self._decisions, self._dropped = None, Counter(), {}

    def choose(self, seen: Mapping[str, tuple[torch.Tensor, torch.Tensor]]) -> str:
        """The model whose ensemble is most confident on this image (the first listed on a tie)."""
        scores = {name: confidence(var, self.label_std[name]) for name, (_, var) in seen.items()}
        return min(scores, key=lambda name: scores[name])

    def act(self, observation: np.ndarray) -> Action:
        """Every model perceives and filters; the most confident plans; every model records the action.

        A model whose perception, filtering or control fails numerically leaves the episode (``dropped``, with
        the reason) and the others go on; the episode fails only when none is left."""
        seen: dict[str, tuple[torch.Tensor, torch.Tensor]] = {}
        beliefs: dict[str, Belief] = {}
        for name in self._active():
            with self._dropping(name):
                seen[name] = self.controllers[name].perceive(observation)
                beliefs[name] = self.controllers[name].track(*seen[name])
        u = None
        while u is None:
            chosen = self.choose({name: seen[name] for name in self._active()})
            decider = self.controllers[chosen]
            with self._dropping(chosen):
                if self._deciding is not None and chosen != self._deciding:
                    decider.take_over(self.controllers[self._deciding])
                u = decider.plan()
        for name in self._active():
            self.controllers[name].applied(Action(u, *seen[name], beliefs[name]))
        self._deciding = chosen
        self._decisions[chosen] += 1
        return Action(u, *seen[chosen], beliefs[chosen])

    def _active(self) -> list[str]:
        return [name for name in self.controllers if name not in self._dropped]

    @contextlib.contextmanager
    def _dropping(self, name: str) -> Iterator[None]:
        """Drop ``name`` from the episode on a numerical failure; re-raise it when it was the last model."""
        try:
            yield
        except EpisodeFailure as exc:
            self._dropped[name] = str(exc)
            if not self._active():
                raise

    def frame(self, observation: np.ndarray, action: Action) -> dict[str, Any]:
        return {**self.controllers[self._deciding or self.primary.model.name].frame(observation, action), "model": self._deciding}

    def finish(self) -> tuple[dict[str, Trajectory], int, dict[str, Any]]:
        """Each model's data for its D, the steps, how many decisions each model made, and which models left
        the episode on a numerical failure (with the reason)."""
        finished = {name: c.finish() for name, c in self.controllers.items()}
        steps = max(f[1] for f in finished.values())  # a model that left the episode stopped counting
        decisions = {name: self._decisions[name] for name in self.controllers}
        return {name: f[0] for name, f in finished.items()}, steps, {"decisions": decisions, "dropped": dict(self._dropped)}

    def episode(
        self, env: ComplexEnv, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False
    ) -> EpisodeResult[dict[str, Trajectory]]:
        return play(self, env, task, seed, beta, max_steps, record)


class SwitchingLearner(LvspcLearner):
    """Algorithm 1 with a :class:`SwitchingController`: one D per model, each model learning from its own."""

    state_keys = ("controllers", "data")
    controller: SwitchingController  # type: ignore[assignment]

    def __init__(self, controller: SwitchingController, *args: Any, **kwargs: Any) -> None:
        super().__init__(controller, *args, **kwargs)  # type: ignore[arg-type]
        self.datasets: dict[str, list[Trajectory]] = {name: [] for name in controller.controllers}

    def learn(self, episode: int, result: EpisodeResult[dict[str, Trajectory]]) -> EpisodeRecord:  # type: ignore[override]
        """Each model's D += its view of the episode; its ρ and GP from its D."""
        learned, sysid_s, gp_s = {}, 0.0, 0.0
        decisions = result.details["decisions"]
        for name, c in self.controller.controllers.items():
            if len(result.trajectory[name]) > 0:
                self.datasets[name].append(result.trajectory[name])
            stats = c.learn(self.datasets[name])
            sysid_s, gp_s = sysid_s + stats.pop("sysid_time_s"), gp_s + stats.pop("gp_time_s")
            dropped = {"dropped": result.details["dropped"][name]} if name in result.details["dropped"] else {}
            learned[name] = {"decisions": decisions[name], **dropped, "rho": c.rho.tolist(), **stats}
        state = "decisions " + ", ".join(f"{name} {n}" for name, n in decisions.items())
        return self.record(episode, result, {"models": learned}, sysid_s, gp_s, state)

    def state(self) -> dict[str, Any]:
        return {
            "controllers": {name: c.state_dict() for name, c in self.controller.controllers.items()},
            "data": {name: [asdict(t) for t in data] for name, data in self.datasets.items()},
        }

    def load_state(self, state: Mapping[str, Any]) -> None:
        if set(state["controllers"]) != set(self.controller.controllers):
            raise ValueError(f"the saved state is of models {sorted(state['controllers'])}, this run switches between {sorted(self.controller.controllers)}")
        for name, c in self.controller.controllers.items():
            c.load_state_dict(state["controllers"][name])
        self.datasets = {name: [Trajectory.from_dict(t) for t in state["data"][name]] for name in self.controller.controllers}
