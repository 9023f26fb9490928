"""The cross-entropy method over action sequences, and PlaNet's planner built on it.

PlaNet (Hafner et al. 2019) plans with CEM in its learned latent space: a diagonal Gaussian over
``horizon × k`` actions (starting at N(0, I)), ``candidates`` sequences drawn and clamped to the action box,
the ``top_k`` by predicted return refit the mean and (population) standard deviation, ``iterations`` times;
the first action of the final mean is executed. The planner takes any :class:`ReturnModel`, so the same
code plans in PlaNet's RSSM and, in the tests, with an env's true dynamics.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

import torch
from torch import Tensor


class ReturnModel(Protocol):
    """A model that predicts the return of action sequences from a (model-specific) state."""

    def imagine_returns(self, state: Any, actions: Tensor) -> Tensor:
        """``actions [N, horizon, k]`` in ``[-1, 1]`` → predicted returns ``[N]``."""
        ...


def cem(
    objective: Callable[[Tensor], Tensor],
    horizon: int,
    action_dim: int,
    candidates: int,
    iterations: int,
    top_k: int,
    generator: torch.Generator,
) -> Tensor:
    """The CEM mean ``[horizon, k]`` maximising ``objective`` (``[N, horizon, k] → [N]``) over ``[-1, 1]``."""
    device = generator.device
    mean = torch.zeros(horizon, action_dim, device=device)
    std = torch.ones(horizon, action_dim, device=device)
    for _ in range(iterations):
        noise = torch.randn(candidates, horizon, action_dim, generator=generator, device=device)
        actions = (mean + std * noise).clamp(-1.0, 1.0)
        elite = actions[objective(actions).topk(top_k).indices]
        mean, std = elite.mean(0), elite.std(0, unbiased=False)
    return mean


def plan(
    model: ReturnModel,
    state: Any,
    horizon: int,
    action_dim: int,
    candidates: int,
    iterations: int,
    top_k: int,
    generator: torch.Generator,
) -> Tensor:
    """PlaNet's planner: the first action ``[k]`` of CEM's plan under ``model`` from ``state``."""
    with torch.no_grad():
        objective = lambda actions: model.imagine_returns(state, actions)  # noqa: E731
        return cem(objective, horizon, action_dim, candidates, iterations, top_k, generator)[0]
