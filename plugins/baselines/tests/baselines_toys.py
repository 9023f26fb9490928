"""A tiny pixel env, its exact return model, and a loop that drives an agent as the baseline harness does."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pytest
import torch

from lvspc_core.contracts.specs import BaselineAgent, BaselineContext

SIZE = 16
STEP = 0.25  # position change per unit action


def draw(x: float) -> np.ndarray:
    """A bright Gaussian blob at horizontal position ``x`` in [-1, 1] on a dark 16×16 frame: ``uint8 [1, 16, 16]``."""
    cols = np.linspace(-1.0, 1.0, SIZE)
    rows = np.linspace(-1.0, 1.0, SIZE)
    blob = np.exp(-((cols[None, :] - x) ** 2 + rows[:, None] ** 2) / (2 * 0.15**2))
    return (20 + 220 * blob).astype(np.uint8)[None]


class DotEnv:
    """Push a dot to a goal: ``x' = clip(x + 0.25 a, −1, 1)``, reward ``−|x' − goal|``, terminated within 0.05
    of the goal, truncated after ``max_steps``. Gymnasium's reset/step signatures."""

    def __init__(self, start: float = -0.8, goal: float = 0.6, max_steps: int = 20) -> None:
        self.start, self.goal, self.max_steps = start, goal, max_steps
        self.action_low = np.array([-1.0], dtype=np.float32)
        self.action_high = np.array([1.0], dtype=np.float32)
        self.x, self.t = start, 0

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self.x, self.t = self.start, 0
        return draw(self.x), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = float(np.clip(np.asarray(action, dtype=np.float64)[0], -1.0, 1.0))
        self.x = float(np.clip(self.x + STEP * a, -1.0, 1.0))
        self.t += 1
        reward = -abs(self.x - self.goal)
        terminated = abs(self.x - self.goal) < 0.05
        return draw(self.x), reward, terminated, self.t >= self.max_steps, {}


class DotReturns:
    """The dot env's exact return model (a :class:`~lvspc_baselines.cem.ReturnModel`); state: ``x [1]``."""

    def __init__(self, goal: float) -> None:
        self.goal = goal

    def imagine_returns(self, state: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        x = state.expand(actions.shape[0])
        total = torch.zeros(actions.shape[0])
        for t in range(actions.shape[1]):
            x = (x + STEP * actions[:, t, 0]).clamp(-1.0, 1.0)
            total = total - (x - self.goal).abs()
        return total


@pytest.fixture(scope="module")
def one_thread() -> Iterator[None]:
    """Tiny networks: a second intra-op thread only adds contention on a busy 2-core machine."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def context(hyperparameters: Mapping[str, Any], seed: int = 0, **overrides: Any) -> BaselineContext:
    env = DotEnv()
    return BaselineContext(
        observation_shape=(1, SIZE, SIZE),
        action_low=env.action_low,
        action_high=env.action_high,
        hyperparameters={**hyperparameters, **overrides},
        seed=seed,
        device=torch.device("cpu"),
    )


@dataclass
class Log:
    decisions: int = 0
    env_steps: int = 0
    returns: list[float] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    losses: list[dict[str, float]] = field(default_factory=list)


def drive(agent: BaselineAgent, env: DotEnv, episodes: int, train: bool = True) -> Log:
    """The harness's loop: each action repeated ``action_repeat`` env steps with the rewards summed;
    training episodes call ``observe`` and ``end_episode``, evaluations only ``reset`` and ``act``."""
    log = Log()
    for _ in range(episodes):
        obs, _ = env.reset()
        agent.reset(obs)
        done, episode_return = False, 0.0
        while not done:
            action = agent.act(obs, explore=train)
            log.actions.append(action)
            reward, terminated, truncated = 0.0, False, False
            for _ in range(agent.action_repeat):
                obs, r, terminated, truncated, _ = env.step(action)
                reward += r
                log.env_steps += 1
                if terminated or truncated:
                    break
            log.decisions += 1
            episode_return += reward
            done = terminated or truncated
            if train:
                log.losses.append(agent.observe(action, reward, obs, terminated, truncated))
        if train:
            log.losses.append(agent.end_episode())
        log.returns.append(episode_return)
    return log
