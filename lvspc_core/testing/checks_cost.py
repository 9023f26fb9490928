"""Contract checks for a :class:`~lvspc_core.contracts.specs.TaskCostSpec`: the task terms and goal its factory builds.

The paper's rule (δ_g, β·‖σᶻ‖, the sum) is the core's, checked once by the core's own tests
(``tests/test_cost_rule.py``); what a plugin supplies is checked here. MPPI scores K predicted trajectories of T
steps at once, so the task terms must be batched, finite, and treat each trajectory on its own; ``reached`` and
``goal_state`` must agree, because δ_g reads ``reached``. z and u are sized by the simple model; the task is
normally the env's first test task.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from lvspc_core.contracts.specs import SimpleModel, TaskCostSpec, TaskTerms
from lvspc_core.control.cost import UNCERTAINTY, PlanningCost, build_cost
from lvspc_core.testing.registry import check
from lvspc_core.testing.subject import Subject

SEED = 0
K, T = 8, 6
TOL = 1e-9
DEVICE = torch.device("cpu")
DTYPE = torch.float64


def _build(spec: TaskCostSpec, task: Mapping[str, Any]) -> PlanningCost:
    return build_cost(spec, task, DEVICE, DTYPE)


def _batch(model: SimpleModel, k: int = K, t: int = T, seed: int = SEED) -> tuple[torch.Tensor, torch.Tensor]:
    """z [k, t, n] from the model's sampled states, u [k, t, m] inside the control bounds."""
    rng = np.random.default_rng(seed)
    z = np.asarray(model.sample_states(rng, k * t), dtype=np.float64).reshape(k, t, model.state_dim)
    u = rng.uniform(model.control_lower, model.control_upper, size=(k, t, model.control_dim))
    return torch.as_tensor(z, dtype=DTYPE), torch.as_tensor(u, dtype=DTYPE)


def _named(terms: TaskTerms) -> dict[str, torch.Tensor]:
    return {**terms.gated, **terms.ungated}


@check("cost", quick=True)
def check_cost_shapes(subject: Subject[TaskCostSpec]) -> None:
    """task_terms gives a TaskTerms of distinct names (not the core's 'uncertainty'), each [K, T]; reached is
    bool [K, T]; goal_state is [n]; sigma_entries index the model's state."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, u = _batch(model)
    terms = cost.task_cost.task_terms(z)
    assert isinstance(terms, TaskTerms), f"task_terms(z) must return a lvspc_core.contracts.specs.TaskTerms, got {type(terms).__name__}"
    named = _named(terms)
    assert named, "task_terms(z) has no terms"
    twice = sorted(set(terms.gated) & set(terms.ungated))
    assert not twice, f"terms {twice} are both gated and ungated"
    assert UNCERTAINTY not in named, f"a task term is named {UNCERTAINTY!r}: the core adds that term itself"
    for name, value in named.items():
        assert isinstance(value, torch.Tensor) and tuple(value.shape) == (K, T), (
            f"term {name!r} has shape {tuple(getattr(value, 'shape', ()))}, expected {(K, T)}"
        )
    reached = cost.reached(z)
    assert tuple(reached.shape) == (K, T) and reached.dtype == torch.bool, (
        f"reached(z) gave {reached.dtype} {tuple(reached.shape)}, expected bool {(K, T)}"
    )
    goal = cost.goal_state()
    assert tuple(goal.shape) == (model.state_dim,), f"goal_state() has shape {tuple(goal.shape)}, expected ({model.state_dim},)"
    outside = [i for i in spec.sigma_entries or () if i >= model.state_dim]
    assert not outside, f"sigma_entries {outside} lie outside model {model.name!r}'s {model.state_dim} state entries"


@check("cost", quick=True)
def check_cost_finite(subject: Subject[TaskCostSpec]) -> None:
    """Every task term is finite on sampled states."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, _ = _batch(model, k=32)
    for name, value in _named(cost.task_cost.task_terms(z)).items():
        bad = ~torch.isfinite(value)
        assert not bad.any(), f"term {name!r} is not finite at {int(bad.sum())} of {value.numel()} steps"


@check("cost")
def check_cost_batch_independent(subject: Subject[TaskCostSpec]) -> None:
    """Each trajectory's terms and reached are the same scored alone or in a batch (nothing is normalised
    across K)."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, _ = _batch(model)
    batch, reached = _named(cost.task_cost.task_terms(z)), cost.reached(z)
    for i in range(K):
        alone = _named(cost.task_cost.task_terms(z[i : i + 1]))
        for name, value in batch.items():
            assert torch.allclose(alone[name][0], value[i], rtol=TOL, atol=TOL, equal_nan=True), (
                f"trajectory {i}: term {name!r} is {alone[name][0].tolist()} alone but {value[i].tolist()} in a batch of {K}"
            )
        assert torch.equal(cost.reached(z[i : i + 1])[0], reached[i]), f"trajectory {i}: reached differs alone and in a batch"


@check("cost")
def check_cost_reached(subject: Subject[TaskCostSpec]) -> None:
    """goal_state() is inside the goal region, and reached marks exactly a visit to it: δ_g reads reached, so
    the terms it gates stop after the visit and count before it."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    goal = cost.goal_state().to(DTYPE)
    assert bool(cost.reached(goal.reshape(1, 1, -1)).all()), "goal_state() is not inside the goal region (reached is False)"
    z, _ = _batch(model, k=1, t=64)
    candidates = z[0][~cost.reached(z)[0]]
    assert len(candidates) > 0, "no sampled state is outside the goal region"
    t0 = T // 2
    away = candidates[0].expand(T, -1).clone()
    visit = away.clone()
    visit[t0] = goal
    reached = cost.reached(torch.stack([away, visit]))
    assert not bool(reached[0].any()) and reached[1].tolist() == [t == t0 for t in range(T)], (
        f"reached(z) does not mark exactly the goal visit at step {t0}: {reached[1].tolist()}"
    )


@check("cost", quick=True)
def check_cost_float32(subject: Subject[TaskCostSpec]) -> str:
    """Built for float32 (the online loop's default dtype), on the runner's device, the task terms stay float32
    there and agree with the float64 terms to float32 precision."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    z, _ = _batch(model)
    reference = _named(_build(spec, task).task_cost.task_terms(z))
    cost = build_cost(spec, task, device, torch.float32)
    for name, value in _named(cost.task_cost.task_terms(z.to(device=device, dtype=torch.float32))).items():
        assert value.dtype == torch.float32 and value.device.type == device.type, (
            f"term {name!r} is {value.dtype} on {value.device} for a cost built for float32 on {device}"
        )
        low = value.to("cpu", torch.float64)
        assert torch.allclose(low, reference[name], rtol=1e-4, atol=1e-4, equal_nan=True), (
            f"term {name!r}: float32 and float64 differ by up to {float((low - reference[name]).abs().nan_to_num().max()):.3g}"
        )
    return f"device {device}"
