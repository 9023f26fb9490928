"""The paper's cost rule, in one place: what MPPI minimises for a task.

Paper (Sec. "Model Predictive Control" and "Cost Functions"): the cost of a predicted trajectory
``(μᶻ_t, σᶻ_t, u_t)_{t=1..T}`` is ``Σ_t c(z_t, σᶻ_t)`` with

    c(z_t, σᶻ_t) = δ_g(t) · Σ gated task terms(z_t) + Σ other task terms(z_t) + β · ‖σᶻ_t[sigma_entries]‖₂

where δ_g(t) is 0 if the goal was reached *before* t and 1 otherwise ("we only wish to hit the target"; the
step that reaches the goal still pays its own terms). A plugin's :class:`~lvspc_core.contracts.specs.TaskCost` supplies
only its task terms, split into those δ_g gates and those it does not, and ``reached(z)``; its
:class:`~lvspc_core.contracts.specs.TaskCostSpec` declares ``sigma_entries``. To change the rule, change this file.

The sum is taken per step over the terms in order (the gated ones, the uncertainty term, the others), then
over the horizon: the same float operations for every cost, so a cost's results do not depend on how its
plugin ordered a sum.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from torch import Tensor

from lvspc_core.contracts.specs import TaskCost, TaskCostSpec, TaskTerms

#: The name of the β·‖σᶻ‖ term in :meth:`PlanningCost.terms` (a task term may not use it).
UNCERTAINTY = "uncertainty"


def goal_memory(reached: Tensor, dtype: torch.dtype) -> Tensor:
    """δ_g ``[..., T]``: 0 where the goal was reached at an earlier step of the same trajectory, else 1.

    ``reached [..., T]`` is bool. A cumulative count rather than cummax, which is several times slower on CPU.
    """
    hits = reached.to(torch.int32)
    before = (torch.cumsum(hits, dim=-1) - hits) > 0
    return (~before).to(dtype)


def uncertainty_penalty(sigma: Tensor, entries: tuple[int, ...] | None) -> Tensor:
    """‖σᶻ_t[entries]‖₂ ``[..., T]``: the Euclidean norm of the one-step standard deviation (None: every entry)."""
    std = sigma if entries is None else sigma[..., list(entries)]
    return torch.linalg.vector_norm(std, dim=-1)


class PlanningCost:
    """A task's terms under the paper's rule: the :class:`~lvspc_core.contracts.specs.TrajectoryCost` MPPI scores."""

    def __init__(self, task_cost: TaskCost, sigma_entries: tuple[int, ...] | None) -> None:
        self.task_cost = task_cost
        self.sigma_entries = sigma_entries

    def reached(self, z: Tensor) -> Tensor:
        return self.task_cost.reached(z)

    def goal_state(self) -> Tensor:
        return self.task_cost.goal_state()

    def terms(self, z: Tensor, sigma: Tensor, u: Tensor, beta: float) -> dict[str, Tensor]:
        """Every per-step term ``[..., T]`` as it enters the sum: the gated ones times δ_g, then
        ``"uncertainty"`` (β·‖σᶻ[sigma_entries]‖), then the ungated ones (for reports and diagnostics)."""
        task = self.task_cost.task_terms(z)
        if not isinstance(task, TaskTerms):
            raise TypeError(f"{type(self.task_cost).__name__}.task_terms must return a TaskTerms, got {type(task).__name__}")
        clash = sorted((set(task.gated) & set(task.ungated)) | ({UNCERTAINTY} & (set(task.gated) | set(task.ungated))))
        if clash:
            raise ValueError(
                f"{type(self.task_cost).__name__}.task_terms: term names {clash} are used twice or are the core's "
                f"{UNCERTAINTY!r}: give each task term its own name"
            )
        out: dict[str, Tensor] = {}
        if task.gated:
            delta = goal_memory(self.task_cost.reached(z), z.dtype)
            out.update({name: delta * value for name, value in task.gated.items()})
        out[UNCERTAINTY] = float(beta) * uncertainty_penalty(sigma, self.sigma_entries)
        out.update(task.ungated)
        return out

    def step_costs(self, z: Tensor, sigma: Tensor, u: Tensor, beta: float) -> Tensor:
        """c(z_t, σᶻ_t) ``[..., T]``: the terms summed per step."""
        return torch.stack(list(self.terms(z, sigma, u, beta).values())).sum(dim=0)

    def __call__(self, z: Tensor, sigma: Tensor, u: Tensor, beta: float) -> Tensor:
        """The trajectory cost ``[...]``: the step costs summed over the horizon."""
        return self.step_costs(z, sigma, u, beta).sum(dim=-1)


def build_cost(spec: TaskCostSpec, task: Mapping[str, Any], device: torch.device | str, dtype: torch.dtype) -> PlanningCost:
    """The planning cost of one episode's ``task``: the spec's task cost under the rule."""
    return PlanningCost(spec.factory(task, torch.device(device), dtype), spec.sigma_entries)
