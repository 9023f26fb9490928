"""The cross-entropy method over action sequences, and PlaNet's planner built on it.

PlaNet (Hafner et al. 2019) plans with CEM in its learned latent space: a diagonal Gaussian over
``horizon × k`` actions (starting at N(0, I)), ``candidates`` sequences drawn and clamped to the action box,
the ``top_k`` by predicted return refit the mean and (population) standard deviation, ``iterations`` times;
the first action of the final mean is executed. The planner takes any :class:`ReturnModel`, so the same
code plans in PlaNet's RSSM and, in the tests, with an env's true dynamics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import torch
from torch import Tensor


class ReturnModel(Protocol):
    """A model that predicts the return of action sequences from a (model-specific) state."""

    def imagine_returns(self, state: Any, actions: Tensor) -> Tensor:
        """``actions [N, horizon, k]`` in ``[-1, 1]`` → predicted returns ``[N]``."""
        ...


@dataclass(frozen=True)
class CemSettings:
    """CEM's search effort, one value for the optimiser and the planner (PlaNet's config fields of these names)."""

    horizon: int  # actions per sequence
    candidates: int  # sequences drawn per iteration
    iterations: int  # refits of the Gaussian
    top_k: int  # elite sequences per refit


def cem(
    objective: Callable[[Tensor], Tensor], action_dim: int, settings: CemSettings, generator: torch.Generator
) -> Tensor:
    """The CEM mean ``[horizon, k]`` maximising ``objective`` (``[N, horizon, k] → [N]``) over ``[-1, 1]``."""
    device = generator.device
    shape = (settings.horizon, action_dim)
    mean = torch.zeros(shape, device=device)
    std = torch.ones(shape, device=device)
    for _ in range(settings.iterations):
        noise = torch.randn(settings.candidates, *shape, generator=generator, device=device)
        actions = (mean + std * noise).clamp(-1.0, 1.0)
        elite = actions[objective(actions).topk(settings.top_k).indices]
        mean, std = elite.mean(0), elite.std(0, unbiased=False)
    return mean


def plan(model: ReturnModel, state: Any, action_dim: int, settings: CemSettings, generator: torch.Generator) -> Tensor:
    """PlaNet's planner: the first action ``[k]`` of CEM's plan under ``model`` from ``state``."""
    with torch.no_grad():
        objective = lambda actions: model.imagine_returns(state, actions)  # noqa: E731
        return cem(objective, action_dim, settings, generator)[0]
