"""Contract checks for a :class:`~lvspc_core.specs.TaskCostSpec` (and the trajectory cost it builds).

MPPI scores K predicted trajectories of T steps at once, so the cost must be batched, finite, and treat each
trajectory on its own. The paper's cost adds β·σᶻ (more predicted uncertainty never lowers the cost when
β > 0, and β = 0 switches it off) and is not memoryless: δ_g = 0 once the goal was reached at an earlier step,
so the distance term stops counting ("we only wish to hit the target"). z, σ and u are sized by the simple
model; the task is normally the env's first test task.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from lvspc_core.specs import SimpleModel, TaskCostSpec, TrajectoryCost, sigma_entries_of
from lvspc_core.testing.registry import check
from lvspc_core.testing.subject import Subject

SEED = 0
K, T = 8, 6
TOL = 1e-9
DEVICE = torch.device("cpu")
DTYPE = torch.float64


def _build(spec: TaskCostSpec, task: Mapping[str, Any]) -> TrajectoryCost:
    return spec.factory(task, DEVICE, DTYPE)


def _batch(model: SimpleModel, k: int = K, t: int = T, seed: int = SEED) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """z [k, t, n] from the model's sampled states, σ ≥ 0 [k, t, n], u [k, t, m] inside the control bounds."""
    rng = np.random.default_rng(seed)
    z = np.asarray(model.sample_states(rng, k * t), dtype=np.float64).reshape(k, t, model.state_dim)
    sigma = np.abs(rng.normal(0.0, 0.1, size=z.shape))
    u = rng.uniform(model.control_lower, model.control_upper, size=(k, t, model.control_dim))
    return tuple(torch.as_tensor(a, dtype=DTYPE) for a in (z, sigma, u))  # type: ignore[return-value]


def _betas(spec: TaskCostSpec) -> list[float]:
    return sorted({1.0, float(spec.beta_max)} - {0.0})


def _step_cost(cost: TrajectoryCost, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
    return torch.stack(list(cost.terms(z, sigma, u, beta).values())).sum(dim=0)


@check("cost", quick=True)
def check_cost_shapes(subject: Subject[TaskCostSpec]) -> None:
    """terms are [K, T] (one named 'uncertainty'), the total is [K] and their sum, reached is bool [K, T]."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, sigma, u = _batch(model)
    terms = cost.terms(z, sigma, u, 1.0)
    assert isinstance(terms, dict) and terms, "terms(...) must return a non-empty dict of named [K, T] tensors"
    assert "uncertainty" in terms, f"terms(...) has no 'uncertainty' term (got {sorted(terms)})"
    for name, value in terms.items():
        assert isinstance(value, torch.Tensor) and tuple(value.shape) == (K, T), (
            f"term {name!r} has shape {tuple(getattr(value, 'shape', ()))}, expected {(K, T)}"
        )
    total = cost(z, sigma, u, 1.0)
    assert isinstance(total, torch.Tensor) and tuple(total.shape) == (K,), (
        f"the total cost has shape {tuple(getattr(total, 'shape', ()))}, expected {(K,)}"
    )
    expected = torch.stack(list(terms.values())).sum(dim=(0, 2))
    assert torch.allclose(total, expected, rtol=TOL, atol=TOL, equal_nan=True), (
        "the total cost is not the sum of its terms over steps"
    )
    reached = cost.reached(z)
    assert tuple(reached.shape) == (K, T) and reached.dtype == torch.bool, (
        f"reached(z) gave {reached.dtype} {tuple(reached.shape)}, expected bool {(K, T)}"
    )
    goal = cost.goal_state()
    assert tuple(goal.shape) == (model.state_dim,), f"goal_state() has shape {tuple(goal.shape)}, expected ({model.state_dim},)"


@check("cost", quick=True)
def check_cost_finite(subject: Subject[TaskCostSpec]) -> None:
    """Every term is finite on sampled states, for β = 0 and the spec's β_max."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, sigma, u = _batch(model, k=32)
    for beta in (0.0, *_betas(spec)):
        for name, value in cost.terms(z, sigma, u, beta).items():
            bad = ~torch.isfinite(value)
            assert not bad.any(), f"term {name!r} is not finite at {int(bad.sum())} of {value.numel()} steps (β={beta})"


@check("cost")
def check_cost_batch_independent(subject: Subject[TaskCostSpec]) -> None:
    """Each trajectory's cost is the same scored alone or in a batch (nothing is normalised across K)."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, sigma, u = _batch(model)
    beta = _betas(spec)[-1]
    total = cost(z, sigma, u, beta).reshape(-1)
    steps = _step_cost(cost, z, sigma, u, beta)
    for i in range(K):
        alone = cost(z[i : i + 1], sigma[i : i + 1], u[i : i + 1], beta).reshape(-1)
        assert torch.allclose(alone[0], total[i], rtol=1e-9, atol=1e-9, equal_nan=True), (
            f"trajectory {i} costs {float(alone[0]):.6g} alone but {float(total[i]):.6g} in a batch of {K}"
        )
        alone_steps = _step_cost(cost, z[i : i + 1], sigma[i : i + 1], u[i : i + 1], beta)
        assert torch.allclose(alone_steps[0], steps[i], rtol=1e-9, atol=1e-9, equal_nan=True), (
            f"trajectory {i}: per-step terms differ alone and in a batch"
        )


@check("cost")
def check_cost_uncertainty_monotone(subject: Subject[TaskCostSpec]) -> None:
    """With β > 0 more σ never lowers the cost and raises it somewhere; with β = 0 σ does not matter."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    z, sigma, u = _batch(model)
    more = sigma + torch.as_tensor(np.abs(np.random.default_rng(SEED + 1).normal(0.0, 0.2, size=sigma.shape)), dtype=DTYPE)
    for beta in _betas(spec):
        low, high = _step_cost(cost, z, sigma, u, beta), _step_cost(cost, z, more, u, beta)
        finite = torch.isfinite(low) & torch.isfinite(high)  # non-finite costs are check_cost_finite's job
        assert finite.any(), f"β={beta}: no step has a finite cost to compare"
        low, high = low[finite], high[finite]
        lower = high < low - TOL * (1 + low.abs())
        assert not lower.any(), f"β={beta}: more uncertainty lowered the cost of {int(lower.sum())} of {low.numel()} steps"
        assert (high > low).any(), f"β={beta}: more uncertainty did not raise the cost of any step"
    low, high = cost(z, sigma, u, 0.0).reshape(-1), cost(z, more, u, 0.0).reshape(-1)
    assert torch.allclose(low, high, rtol=TOL, atol=TOL, equal_nan=True), "with β = 0 the cost still depends on σ"


@check("cost")
def check_cost_goal_memory(subject: Subject[TaskCostSpec]) -> None:
    """δ_g: after the goal is hit at step t₀, the distance term stops counting at later steps of that trajectory.

    Two trajectories sit at the same non-goal state except that the second visits ``goal_state()`` at t₀:
    before t₀ their step costs are equal, after t₀ the second's must be strictly lower.
    """
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    goal = cost.goal_state().to(DTYPE)
    assert bool(cost.reached(goal.reshape(1, 1, -1)).all()), "goal_state() is not inside the goal region (reached is False)"
    z, _, u = _batch(model, k=1, t=64)
    defined = torch.isfinite(_step_cost(cost, z, torch.zeros_like(z), u, 0.0))[0]
    candidates = z[0][~cost.reached(z)[0] & defined]
    assert len(candidates) > 0, "no sampled state is both outside the goal region and of finite cost"
    t0 = T // 2
    away = candidates[0].expand(T, -1).clone()
    visit = away.clone()
    visit[t0] = goal
    zz = torch.stack([away, visit])
    sigma = torch.zeros_like(zz)
    uu = u[:, :T].expand(2, -1, -1)
    reached = cost.reached(zz)
    assert not bool(reached[0].any()) and bool(reached[1, t0]), "reached(z) does not mark exactly the goal visit"
    steps = _step_cost(cost, zz, sigma, uu, 0.0)
    assert torch.allclose(steps[0, :t0], steps[1, :t0], rtol=TOL, atol=TOL), (
        "step costs before the goal is reached depend on a later goal visit"
    )
    later = steps[1, t0 + 1 :] < steps[0, t0 + 1 :] - TOL * (1 + steps[0, t0 + 1 :].abs())
    assert bool(later.all()), (
        f"after the goal was reached at step {t0}, later steps still cost {steps[1, t0 + 1:].tolist()} against "
        f"{steps[0, t0 + 1:].tolist()} for a trajectory that never reached it: the distance term is not "
        "switched off by δ_g"
    )


@check("cost", quick=True)
def check_cost_float32(subject: Subject[TaskCostSpec]) -> str:
    """Built for float32 (the online loop's default dtype), on the runner's device, the cost stays float32 there
    and agrees with the float64 cost to float32 precision."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    z, sigma, u = _batch(model)
    beta = _betas(spec)[-1]
    reference = _step_cost(_build(spec, task), z, sigma, u, beta)
    cost = spec.factory(task, device, torch.float32)
    low = [a.to(device=device, dtype=torch.float32) for a in (z, sigma, u)]
    for name, value in cost.terms(*low, beta).items():
        assert value.dtype == torch.float32 and value.device.type == device.type, (
            f"term {name!r} is {value.dtype} on {value.device} for a cost built for float32 on {device}"
        )
    total = cost(*low, beta)
    assert total.dtype == torch.float32, f"the total cost is {total.dtype} for a cost built for float32"
    steps = _step_cost(cost, *low, beta).to("cpu", torch.float64)
    assert torch.allclose(steps, reference, rtol=1e-4, atol=1e-4, equal_nan=True), (
        f"float32 and float64 step costs differ by up to {float((steps - reference).abs().nan_to_num().max()):.3g}"
    )
    return f"device {device}"


@check("cost")
def check_cost_sigma_entries(subject: Subject[TaskCostSpec]) -> str:
    """A cost that declares ``sigma_entries`` reads σ there only: with NaN (MPPI's filler) or any other values in
    the undeclared entries, every step cost is unchanged."""
    spec, model, task = subject.spec, subject.paired_model(), subject.paired_task()
    cost = _build(spec, task)
    entries = sigma_entries_of(cost, model.state_dim)
    if entries is None:
        return "σ of every state entry is read"
    z, sigma, u = _batch(model)
    others = [i for i in range(model.state_dim) if i not in entries]
    filled = {"NaN": torch.full_like(sigma[..., others], float("nan")), "other values": 10.0 * sigma[..., others] + 1.0}
    for beta in _betas(spec):
        reference = _step_cost(cost, z, sigma, u, beta)
        for label, values in filled.items():
            changed = sigma.clone()
            changed[..., others] = values
            steps = _step_cost(cost, z, changed, u, beta)
            assert torch.allclose(steps, reference, rtol=TOL, atol=TOL, equal_nan=True), (
                f"sigma_entries = {entries} but the cost changes with {label} in σ's entries {others} (β={beta}): "
                "declare every entry the cost reads"
            )
    return f"σ read at entries {list(entries)} of {model.state_dim}"
