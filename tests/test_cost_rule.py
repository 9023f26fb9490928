"""The paper's cost rule (lvspc_core.control.cost) against hand-computed values: δ_g, β·‖σᶻ‖ and the sum.

The task cost here is a bare table of terms, so every number below is computed by hand from the rule's
definition: c_t = δ_g(t)·Σ gated_t + β·‖σᶻ_t[entries]‖₂ + Σ ungated_t, total Σ_t c_t, δ_g(t) = 0 iff the goal
was reached at a step before t.
"""

from __future__ import annotations

import math

import pytest
import torch

from lvspc_core.contracts.specs import TaskTerms
from lvspc_core.control.cost import UNCERTAINTY, PlanningCost, build_cost, goal_memory, uncertainty_penalty
from lvspc_core.testing.toys import toy_cost_spec

F64 = torch.float64


class TableCost:
    """Terms read off z itself: z[..., 0] is the gated term, z[..., 1] the ungated one, z[..., 2] > 0.5 the goal."""

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={"distance": z[..., 0]}, ungated={"collision": z[..., 1]})

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        return z[..., 2] > 0.5

    def goal_state(self) -> torch.Tensor:
        return torch.tensor([0.0, 0.0, 1.0], dtype=F64)


def _z(distance: list[float], collision: list[float], goal: list[int]) -> torch.Tensor:
    return torch.tensor([list(zip(distance, collision, goal, strict=True))], dtype=F64)


U = torch.zeros(1, 4, 1, dtype=F64)


def test_goal_memory_is_zero_only_after_a_step_that_reached_the_goal() -> None:
    reached = torch.tensor([[False, True, False, True, False], [False] * 5, [True] + [False] * 4])
    assert goal_memory(reached, F64).tolist() == [[1, 1, 0, 0, 0], [1, 1, 1, 1, 1], [1, 0, 0, 0, 0]]


def test_gated_terms_stop_after_the_goal_and_ungated_ones_do_not() -> None:
    cost = PlanningCost(TableCost(), None)
    z = _z([3.0, 2.0, 5.0, 7.0], [10.0, 0.0, 10.0, 1.0], [0, 1, 0, 0])
    terms = cost.terms(z, torch.zeros_like(z), U, 0.0)
    assert list(terms) == ["distance", UNCERTAINTY, "collision"]
    assert terms["distance"][0].tolist() == [3.0, 2.0, 0.0, 0.0]  # the reaching step still pays its distance
    assert terms["collision"][0].tolist() == [10.0, 0.0, 10.0, 1.0]
    assert terms[UNCERTAINTY][0].tolist() == [0.0] * 4
    assert cost(z, torch.zeros_like(z), U, 0.0).item() == 3.0 + 2.0 + 10.0 + 10.0 + 1.0


def test_the_uncertainty_term_is_beta_times_the_norm_of_the_declared_entries() -> None:
    z = _z([1.0] * 4, [0.0] * 4, [0] * 4)
    sigma = torch.tensor([[[3.0, 4.0, 12.0]] * 4], dtype=F64)
    everything = PlanningCost(TableCost(), None).terms(z, sigma, U, 2.0)[UNCERTAINTY]
    assert everything[0].tolist() == [2.0 * 13.0] * 4  # ‖(3, 4, 12)‖ = 13
    first_two = PlanningCost(TableCost(), (0, 1)).terms(z, sigma, U, 2.0)[UNCERTAINTY]
    assert first_two[0].tolist() == [2.0 * 5.0] * 4  # ‖(3, 4)‖ = 5
    nan_elsewhere = sigma.clone()
    nan_elsewhere[..., 2] = math.nan  # MPPI's filler for undeclared entries
    assert PlanningCost(TableCost(), (0, 1)).terms(z, nan_elsewhere, U, 2.0)[UNCERTAINTY][0].tolist() == [10.0] * 4


def test_the_total_is_every_term_summed_per_step_then_over_the_horizon() -> None:
    z = _z([3.0, 2.0, 5.0, 7.0], [10.0, 0.0, 10.0, 1.0], [0, 1, 0, 0])
    sigma = torch.tensor([[[0.0, 3.0, 4.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [1.0, 0.0, 0.0]]], dtype=F64)
    cost = PlanningCost(TableCost(), None)
    # per step: distance·δ_g + 0.5·‖σ‖ + collision
    steps = [3.0 + 0.5 * 5.0 + 10.0, 2.0 + 0.5 * 1.0 + 0.0, 0.0 + 0.0 + 10.0, 0.0 + 0.5 * 1.0 + 1.0]
    assert cost.step_costs(z, sigma, U, 0.5)[0].tolist() == steps
    assert cost(z, sigma, U, 0.5).item() == sum(steps)


def test_more_uncertainty_never_lowers_the_cost_and_beta_zero_removes_the_term() -> None:
    gen = torch.Generator().manual_seed(0)
    z = torch.rand(16, 5, 3, generator=gen, dtype=F64)
    low = torch.rand(16, 5, 3, generator=gen, dtype=F64)
    high = low + torch.rand(16, 5, 3, generator=gen, dtype=F64)
    u = torch.zeros(16, 5, 1, dtype=F64)
    cost = PlanningCost(TableCost(), None)
    assert bool((cost.step_costs(z, high, u, 1.5) >= cost.step_costs(z, low, u, 1.5)).all())
    assert bool((cost(z, high, u, 1.5) > cost(z, low, u, 1.5)).all())
    torch.testing.assert_close(cost(z, high, u, 0.0), cost(z, low, u, 0.0), rtol=0, atol=0)
    expected = (z[..., 0] * goal_memory(z[..., 2] > 0.5, F64) + z[..., 1]).sum(-1)
    torch.testing.assert_close(cost(z, high, u, 0.0), expected, rtol=1e-15, atol=0)


def test_a_task_term_may_not_take_the_cores_name_or_be_gated_and_ungated() -> None:
    class Named(TableCost):
        def task_terms(self, z):
            return TaskTerms(gated={UNCERTAINTY: z[..., 0]})

    class Twice(TableCost):
        def task_terms(self, z):
            return TaskTerms(gated={"d": z[..., 0]}, ungated={"d": z[..., 1]})

    z = _z([1.0] * 4, [0.0] * 4, [0] * 4)
    for broken in (Named(), Twice()):
        with pytest.raises(ValueError, match="give each task term its own name"):
            PlanningCost(broken, None).terms(z, torch.zeros_like(z), U, 1.0)


def test_uncertainty_penalty_is_the_euclidean_norm() -> None:
    sigma = torch.tensor([[1.0, 2.0, 2.0]], dtype=F64)
    assert uncertainty_penalty(sigma, None).tolist() == [3.0]
    assert uncertainty_penalty(sigma, (2,)).tolist() == [2.0]


def test_build_cost_applies_the_specs_sigma_entries() -> None:
    spec = toy_cost_spec()
    cost = build_cost(spec, {"goal": [1.0], "start": [0.0, 0.0]}, "cpu", F64)
    assert cost.sigma_entries is spec.sigma_entries is None
    z = torch.tensor([[[0.0, 0.0], [1.0, 0.0], [0.0, 0.0]]], dtype=F64)
    sigma = torch.tensor([[[3.0, 4.0]] * 3], dtype=F64)
    assert cost(z, sigma, torch.zeros(1, 3, 1, dtype=F64), 1.0).item() == 1.0 + 0.0 + 0.0 + 3 * 5.0
