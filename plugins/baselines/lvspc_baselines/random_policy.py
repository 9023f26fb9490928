"""``random``: uniform random actions, each held for ``action_repeat`` env steps — the floor a learner must beat.

It is the policy CURL and PlaNet start from (CURL's ``init_steps``, PlaNet's ``seed_episodes``) at the same
action repeat, and it acts so in evaluations too, so its success on an env's test tasks says how much of a
learner's success the task gives away (on the tethered mass with the paper's episodes: most of it;
docs/results/baselines.md). It learns nothing: ``observe`` and ``end_episode`` only count.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch
from pydantic import Field

from lvspc_core.contracts.specs import BaselineContext

from lvspc_baselines.agent import Hyperparameters, action_bounds, validated


class RandomConfig(Hyperparameters):
    action_repeat: int = Field(4, ge=1, description="env steps each random action is held (the baselines' quick value)")


PRESETS: dict[str, dict[str, Any]] = {
    "dmc": RandomConfig(action_repeat=8).model_dump(),  # CURL's released cartpole setting, as CURL's dmc preset
    "paper": RandomConfig(action_repeat=8).model_dump(),  # CURL's and PlaNet's cartpole value
    "quick": RandomConfig().model_dump(),
    "smoke": RandomConfig(action_repeat=2).model_dump(),
}


class RandomAgent:
    """A :class:`~lvspc_core.contracts.specs.BaselineAgent` drawing each action uniformly in the env's bounds."""

    algorithm = "random"

    def __init__(self, ctx: BaselineContext) -> None:
        cfg = validated(RandomConfig, ctx.hyperparameters, self.algorithm)
        self.action_repeat = cfg.action_repeat
        self._low, self._high = action_bounds(ctx, self.algorithm)
        self.generator = torch.Generator().manual_seed(ctx.seed)
        self.steps = 0  # decisions observed
        self.episodes = 0  # training episodes ended

    def reset(self, observation: np.ndarray) -> None:
        pass

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        unit = torch.rand(self._low.shape, generator=self.generator).numpy()
        return (self._low + unit * (self._high - self._low)).astype(np.float32)

    def observe(
        self, action: np.ndarray, reward: float, next_observation: np.ndarray, terminated: bool, truncated: bool
    ) -> dict[str, float]:
        self.steps += 1
        return {}

    def end_episode(self) -> dict[str, float]:
        self.episodes += 1
        return {}

    def fine_tune(self, learning_rate: float) -> None:
        """Nothing to fine-tune."""

    def state_dict(self) -> dict[str, Any]:
        return {
            "algorithm": self.algorithm,
            "generator": self.generator.get_state(),
            "counters": {"steps": self.steps, "episodes": self.episodes},
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        if state.get("algorithm") != self.algorithm:
            raise ValueError(f"checkpoint is of a {state.get('algorithm')!r} agent, not {self.algorithm!r}")
        self.generator.set_state(torch.as_tensor(state["generator"], dtype=torch.uint8))
        self.steps, self.episodes = int(state["counters"]["steps"]), int(state["counters"]["episodes"])
