"""What CURL and PlaNet share as :class:`~lvspc_core.contracts.specs.BaselineAgent` s: the decision loop's bookkeeping.

Each observation enters an agent's running memory (CURL's frame stack, PlaNet's belief) exactly once:
``reset`` and ``observe`` enter theirs, and ``act`` enters its observation only when the previous call was
``act`` — an evaluation episode, where the harness never calls ``observe``. The replay opens an episode at
the first ``observe`` (so evaluation episodes never reach it) and closes it at ``end_episode``.

Agents act in the unit box ``[-1, 1]^k`` (tanh policies, CEM's clamp) and map to the env's bounds at the
boundary. All randomness after construction comes from two seeded ``torch.Generator`` s (one on the CPU for
indices and random actions, one on the agent's device for noise), whose states are in ``state_dict``, so a
resumed run continues exactly as an uninterrupted one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from typing import Any, TypeVar

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, ValidationError
from torch import nn

from lvspc_core.contracts.specs import BaselineContext

from lvspc_baselines.encoder import CONV_CHANNELS
from lvspc_baselines.replay import EpisodeReplay


class Hyperparameters(BaseModel):
    """An agent's hyperparameters: strict (no "3" → 3 from ``--set``), frozen, and no unknown names."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)


C = TypeVar("C", bound=Hyperparameters)


def validated(config_type: type[C], hyperparameters: Mapping[str, Any], algorithm: str) -> C:
    """The agent's config, or one line naming each bad hyperparameter."""
    try:
        return config_type.model_validate(dict(hyperparameters))
    except ValidationError as err:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in err.errors())
        allowed = sorted(config_type.model_fields)
        raise ValueError(f"{algorithm} hyperparameters: {problems} (allowed: {allowed})") from None


def action_bounds(ctx: BaselineContext, algorithm: str) -> tuple[np.ndarray, np.ndarray]:
    """The env's action bounds as float32, or one line saying why they are unusable."""
    low = np.asarray(ctx.action_low, dtype=np.float32)
    high = np.asarray(ctx.action_high, dtype=np.float32)
    if low.shape != high.shape or low.ndim != 1 or not np.all(high > low):
        raise ValueError(f"{algorithm}: action bounds must be 1-D with high > low, got {low} and {high}")
    return low, high


def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """Polyak averaging ``θ' ← (1 − τ) θ' + τ θ`` (SAC's target networks, CURL's momentum key encoder)."""
    with torch.no_grad():
        for t, s in zip(target.parameters(), source.parameters(), strict=True):
            t.lerp_(s, tau)


class PixelAgent(ABC):
    """Bookkeeping of one baseline agent; subclasses supply the networks, the policy and the updates."""

    algorithm: str
    cfg: Hyperparameters
    architecture_fields: tuple[str, ...]  # the hyperparameters that fix the networks' shapes

    def __init__(self, ctx: BaselineContext, action_repeat: int, replay_capacity: int) -> None:
        self.ctx = ctx
        self.action_repeat = action_repeat
        self.device = torch.device(ctx.device)
        self.frame_shape = tuple(int(v) for v in ctx.observation_shape)
        low, high = action_bounds(ctx, self.algorithm)
        self._low, self._high = low, high
        self.action_dim = int(low.shape[0])
        self.cpu_generator = torch.Generator().manual_seed(ctx.seed)
        self.generator = (
            self.cpu_generator if self.device.type == "cpu" else torch.Generator(self.device).manual_seed(ctx.seed)
        )
        self.replay = EpisodeReplay(self.frame_shape, self.action_dim, replay_capacity)
        self.steps = 0  # decisions observed
        self.updates = 0  # gradient updates done
        self.episodes = 0  # training episodes ended
        self._first_frame: np.ndarray | None = None
        self._entered = False
        self._last_action = np.zeros(self.action_dim, dtype=np.float32)

    # ----------------------------------------------------------------------------------------- the loop

    def reset(self, observation: np.ndarray) -> None:
        frame = self._frame(observation)
        self._first_frame = frame
        self._last_action = np.zeros(self.action_dim, dtype=np.float32)
        self._begin(frame)
        self._entered = True

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        if self._first_frame is None:
            raise RuntimeError(f"{self.algorithm}: act() before reset(); reset each episode with its first frame")
        if not self._entered:
            self._enter(self._last_action, self._frame(observation))
        self._entered = False
        unit = np.clip(self._policy(explore), -1.0, 1.0).astype(np.float32)
        self._last_action = unit
        return self._low + (unit + 1.0) * 0.5 * (self._high - self._low)

    def observe(
        self, action: np.ndarray, reward: float, next_observation: np.ndarray, terminated: bool, truncated: bool
    ) -> dict[str, float]:
        if self._first_frame is None:
            raise RuntimeError(f"{self.algorithm}: observe() before reset(); reset each episode with its first frame")
        unit = np.clip(2.0 * (np.asarray(action, dtype=np.float32) - self._low) / (self._high - self._low) - 1.0, -1, 1)
        frame = self._frame(next_observation)
        if not self.replay.is_open:
            self.replay.start(self._first_frame)
        self.replay.add(unit, reward, frame, terminated)
        self._last_action = unit.astype(np.float32)
        self._enter(self._last_action, frame)
        self._entered = True
        self.steps += 1
        return self._after_step()

    def end_episode(self) -> dict[str, float]:
        if not self.replay.is_open:
            return {}
        self.replay.finish()
        self.episodes += 1
        return self._after_episode()

    def _frame(self, observation: np.ndarray) -> np.ndarray:
        frame = np.asarray(observation)
        if frame.dtype != np.uint8 or frame.shape != self.frame_shape:
            raise ValueError(
                f"{self.algorithm}: observations must be uint8 {list(self.frame_shape)} (the Gymnasium bridge's "
                f"frames), got {frame.dtype} {list(frame.shape)}"
            )
        return frame

    def _random_action(self) -> np.ndarray:
        return (torch.rand(self.action_dim, generator=self.cpu_generator) * 2 - 1).numpy()

    def fine_tune(self, learning_rate: float) -> None:
        """Every optimiser (CURL's four, PlaNet's one) steps at ``learning_rate``: the paper's 1e-4 after
        pre-training, one value for all as the paper gives one."""
        for optimiser in self._optimisers().values():
            for group in optimiser.param_groups:
                group["lr"] = learning_rate

    # ----------------------------------------------------------------------------------------- subclasses

    @abstractmethod
    def _begin(self, frame: np.ndarray) -> None:
        """Restart the running memory at an episode's first frame."""

    @abstractmethod
    def _enter(self, action: np.ndarray, frame: np.ndarray) -> None:
        """Fold in the frame that followed ``action`` (unit box)."""

    @abstractmethod
    def _policy(self, explore: bool) -> np.ndarray:
        """An action in the unit box from the running memory."""

    @abstractmethod
    def _after_step(self) -> dict[str, float]:
        """Updates due after a stored transition."""

    @abstractmethod
    def _after_episode(self) -> dict[str, float]:
        """Updates due after a stored episode."""

    @abstractmethod
    def _modules(self) -> dict[str, nn.Module]: ...

    @abstractmethod
    def _optimisers(self) -> dict[str, torch.optim.Optimizer]: ...

    def _architecture(self) -> dict[str, Any]:
        """What fixes the networks' shapes (a checkpoint loads only into an agent with the same)."""
        return {
            "observation_shape": list(self.frame_shape),
            "action_dim": self.action_dim,
            "conv_channels": list(CONV_CHANNELS),
            **{name: getattr(self.cfg, name) for name in self.architecture_fields},
        }

    # ----------------------------------------------------------------------------------------- state

    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers, replay, generator states and counters, taken between episodes."""
        return {
            "algorithm": self.algorithm,
            "architecture": self._architecture(),
            "networks": {name: m.state_dict() for name, m in self._modules().items()},
            "optimisers": {name: o.state_dict() for name, o in self._optimisers().items()},
            "replay": self.replay.state_dict(),
            "generators": {"cpu": self.cpu_generator.get_state(), "device": self.generator.get_state()},
            "counters": {"steps": self.steps, "updates": self.updates, "episodes": self.episodes},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore a checkpoint; the learning rates stay this agent's own (the harness re-applies ``fine_tune``)."""
        if state.get("algorithm") != self.algorithm:
            raise ValueError(f"checkpoint is of a {state.get('algorithm')!r} agent, not {self.algorithm!r}")
        mine, theirs = self._architecture(), dict(state["architecture"])
        if mine != theirs:
            keys = sorted(k for k in mine.keys() | theirs.keys() if mine.get(k) != theirs.get(k))
            diff = {k: (theirs.get(k), mine.get(k)) for k in keys}
            raise ValueError(
                f"{self.algorithm} checkpoint was made for other networks (checkpoint, this agent): {diff}; "
                "resume with the same env and architecture hyperparameters"
            )
        for name, module in self._modules().items():
            module.load_state_dict(state["networks"][name])
        for name, opt in self._optimisers().items():
            lrs = [g["lr"] for g in opt.param_groups]
            opt.load_state_dict(state["optimisers"][name])
            for group, lr in zip(opt.param_groups, lrs, strict=True):
                group["lr"] = lr
        self.replay.load_state_dict(state["replay"])
        self.cpu_generator.set_state(torch.as_tensor(state["generators"]["cpu"], dtype=torch.uint8))
        if self.generator is not self.cpu_generator:
            self.generator.set_state(torch.as_tensor(state["generators"]["device"], dtype=torch.uint8))
        counters = state["counters"]
        self.steps, self.updates = int(counters["steps"]), int(counters["updates"])
        self.episodes = int(counters["episodes"])
        self._first_frame = None
