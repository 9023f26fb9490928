"""MPPI (Williams et al.) over the simple model, with a cost that sees the GP's one-step uncertainty.

The paper (Sec. "Model Predictive Control") does not compute an *expected* cost: the GP variance says how far
the simple model can be trusted, not how spread the state is. So each sampled control sequence is rolled out
by propagating the mean, ``z_{t+1} = f̂(z_t, u_t) + μ_f(z_t, u_t)``, and the one-step standard deviation
``σᶻ_{t+1} = sqrt(diag Q(z_t, u_t))`` of every transition is recorded beside it. The cost receives the whole
``(μᶻ, σᶻ, u)`` trajectory at once because it is not memoryless (δ_g switches the goal term off once the goal
was reached earlier in the same trajectory).

Indexing: the cost sees the states *after* each action, ``z[:, t] = z_{t+1}`` for ``t = 0..T-1``, and
``sigma[:, t]`` is the uncertainty of the transition that produced ``z[:, t]``, i.e. evaluated at
``(z_t, u_t)``. ``u[:, t]`` is the action applied at ``z_t``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch
from torch import Tensor

from lvspc_core.config import MPPIConfig
from lvspc_core.contracts.specs import TrajectoryCost, TransitionModel, sigma_entries_of
from lvspc_core.devices import intra_op_threads

Dynamics = Callable[[Tensor, Tensor], Tensor]


def variance_knots(steps: int, stride: int) -> list[int]:
    """Rollout steps at which σ is evaluated: every ``stride``-th one and the last (so none is extrapolated)."""
    knots = list(range(0, steps, stride))
    if knots[-1] != steps - 1:
        knots.append(steps - 1)
    return knots


def _interpolation(knots: list[int], steps: int, device: torch.device, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
    """For every step t, the knot ``left`` at or before it (never the last) and ``(t − k_left)/(k_right − k_left)``."""
    k = torch.as_tensor(knots, device=device)
    t = torch.arange(steps, device=device)
    left = (torch.searchsorted(k, t, right=True) - 1).clamp(max=len(knots) - 2)
    weight = (t - k[left]).to(dtype) / (k[left + 1] - k[left]).to(dtype)
    return left, weight


def _bound(values: Sequence[float] | Tensor, device: torch.device, dtype: torch.dtype) -> Tensor:
    return torch.as_tensor(values, device=device, dtype=dtype).reshape(-1).clone()


class MPPI:
    """Sampling-based MPC: K perturbed control sequences around a nominal plan, weighted by exp(−S/λ).

    Per command (``cfg.iterations`` times): draw ``K − 1`` Gaussian perturbations with std
    ``cfg.noise_std × half-range`` of each control, clamp the perturbed sequences to the control bounds (so the
    cost is evaluated on actions that can actually be executed), keep the nominal plan itself as sample 0 (MPPI
    then never does worse than its warm start on the model), roll everything out, and replace the plan by the
    importance-weighted mean of the samples with weights ``softmax(−(S − min S)/λ)``. A convex combination of
    in-bound sequences is in bounds, so the plan is too. There is no control cost (paper).

    Warm start: the executed first action is dropped and the plan is shifted left by one step, the freed last
    step taking the reset action. The shift happens at the start of the next ``command`` so that, between
    commands, ``plan`` and ``last_rollout`` show the optimised plan (for videos).

    ``generator`` must live on ``device``; with the same seed, the same sequence of commands is reproduced
    exactly (all randomness is drawn from it).
    """

    def __init__(
        self,
        dynamics: Dynamics,
        control_lower: Sequence[float] | Tensor,
        control_upper: Sequence[float] | Tensor,
        cfg: MPPIConfig,
        generator: torch.Generator,
        device: torch.device | str,
        dtype: torch.dtype,
        transition: TransitionModel | None = None,
    ) -> None:
        if cfg.temperature is None:
            raise ValueError(
                "MPPIConfig.temperature is None: give MPPI its λ (the runner takes the task cost's "
                "TaskCostSpec.temperature)"
            )
        self.dynamics = dynamics
        self.cfg = cfg
        self.generator = generator
        self.device = torch.device(device)
        self.dtype = dtype
        self.transition = transition
        self.lower = _bound(control_lower, self.device, dtype)
        self.upper = _bound(control_upper, self.device, dtype)
        if self.lower.shape != self.upper.shape or not bool(torch.all(self.lower < self.upper)):
            raise ValueError(f"control bounds must have equal sizes and lower < upper, got {self.lower} / {self.upper}")
        self.control_dim = int(self.lower.numel())
        self.noise_scale = cfg.noise_std * 0.5 * (self.upper - self.lower)
        # The "do nothing" action where the bounds allow it, else the nearest bound.
        self.default_action = torch.clamp(torch.zeros_like(self.lower), self.lower, self.upper)
        self.plan: Tensor = torch.empty(0)
        self._last: tuple[Tensor, TrajectoryCost, float] | None = None  # (z0, cost, β) of the last command
        self._evaluated: tuple[Tensor, Tensor, float] | None = None
        self._shift_pending = False
        self.reset()

    @property
    def horizon(self) -> int:
        return self.cfg.horizon

    @property
    def samples(self) -> int:
        return self.cfg.samples

    def reset(self) -> None:
        """New episode: the nominal plan is the default action at every step; nothing is carried over."""
        self.plan = self.default_action.expand(self.cfg.horizon, self.control_dim).clone()
        self._last = None
        self._evaluated = None
        self._shift_pending = False

    def _evaluate_plan(self) -> tuple[Tensor, Tensor, float]:
        # Lazily, on first access: a rollout of one sequence costs as many torch ops as one of K, which would
        # double the time of every command for a result only videos and debugging look at.
        if self._last is None:
            empty = torch.empty(0, device=self.device, dtype=self.dtype)
            return empty, empty, float("nan")
        if self._evaluated is None:
            z0, cost, beta = self._last
            with torch.inference_mode():
                z, sigma = self.rollout(z0, self.plan.unsqueeze(0))
                plan_cost = float(cost(z, sigma, self.plan.unsqueeze(0), beta)[0])
                rollout = torch.cat([z0.to(z).reshape(1, -1), z[0]], dim=0)
            self._evaluated = (rollout.clone(), sigma[0].clone(), plan_cost)
        return self._evaluated

    @property
    def last_rollout(self) -> Tensor:
        """Mean states ``[T + 1, n]`` of the last optimised plan from the state it was planned at (z0 first)."""
        return self._evaluate_plan()[0]

    @property
    def last_sigma(self) -> Tensor:
        """One-step standard deviations ``[T, n]`` along ``last_rollout`` (zeros without a transition model)."""
        return self._evaluate_plan()[1]

    @property
    def last_cost(self) -> float:
        """The trajectory cost of the last optimised plan (NaN before the first command)."""
        return self._evaluate_plan()[2]

    def warm_start(self) -> Tensor:
        """The nominal plan the next ``command`` starts from (the current plan shifted once a command ran)."""
        if not self._shift_pending:
            return self.plan.clone()
        return torch.cat([self.plan[1:], self.default_action.unsqueeze(0)], dim=0)

    def continue_from(self, other: MPPI) -> None:
        """Plan on from ``other``'s plan (shifted as its next command would shift it): another simple model's
        planner that made the last decision (lvspc_core/switching.py). Same horizon and controls only."""
        plan = other.warm_start().to(device=self.device, dtype=self.dtype)
        if plan.shape != self.plan.shape:
            raise ValueError(f"cannot continue from a plan of shape {tuple(plan.shape)}: this planner's is {tuple(self.plan.shape)}")
        self.plan = torch.clamp(plan, self.lower, self.upper)
        self._last, self._evaluated, self._shift_pending = None, None, False

    def rollout(
        self, z0: Tensor, u: Tensor, with_sigma: bool = True, sigma_entries: tuple[int, ...] | None = None
    ) -> tuple[Tensor, Tensor]:
        """Mean states after each action ``[K, T, n]`` and their one-step std ``[K, T, n]`` for ``u [K, T, k]``.

        The variance does not change the mean, so it is evaluated once on all ``K·T`` flat (state, action)
        pairs after the mean rollout instead of step by step — or, with ``cfg.variance_stride = s > 1``, on
        every s-th step and the last one, σ linearly interpolated in between (an approximation; its error:
        docs/performance.md, *Control step*). ``with_sigma=False`` (β = 0: the cost ignores σ)
        skips it and returns zeros. With ``sigma_entries`` (the cost's declaration), only those entries' σ is
        computed and the others are NaN.
        """
        samples, steps, _ = u.shape
        z = z0.to(device=self.device, dtype=self.dtype).reshape(1, -1).expand(samples, -1)
        states = []
        with intra_op_threads(self.cfg.rollout_threads):
            for t in range(steps):
                u_t = u[:, t]
                nxt = self.dynamics(z, u_t)
                if self.transition is not None:
                    nxt = nxt + self.transition.mean_correction(z, u_t)
                states.append(nxt)
                z = nxt
        after = torch.stack(states, dim=1)
        if self.transition is None or not with_sigma:
            return after, torch.zeros_like(after)
        before = torch.cat([z0.to(after).reshape(1, 1, -1).expand(samples, 1, -1), after[:, :-1]], dim=1)
        knots = variance_knots(steps, self.cfg.variance_stride)
        u_at = u
        if len(knots) < steps:  # strided: only the knots (stride 1 takes every step as it is, without a copy)
            index = torch.as_tensor(knots, device=after.device)
            before, u_at = before[:, index], u[:, index]
        n = after.shape[-1]
        flat_z, flat_u = before.reshape(-1, n), u_at.reshape(-1, self.control_dim)
        if sigma_entries is None:
            var = self.transition.variance(flat_z, flat_u)
        else:
            var = torch.full((flat_z.shape[0], n), float("nan"), device=after.device, dtype=after.dtype)
            var[:, list(sigma_entries)] = self.transition.variance(flat_z, flat_u, outputs=sigma_entries)
        sigma = torch.sqrt(torch.clamp(var, min=0.0)).reshape(samples, len(knots), n)
        if len(knots) < steps:
            left, weight = _interpolation(knots, steps, after.device, after.dtype)
            sigma = torch.lerp(sigma[:, left], sigma[:, left + 1], weight.reshape(1, -1, 1))
        return after, sigma

    def sample(self, nominal: Tensor) -> Tensor:
        """One iteration's K control sequences ``[K, T, k]`` around ``nominal [T, k]``, the nominal itself first."""
        k, t, c = self.cfg.samples, self.cfg.horizon, self.control_dim
        noise = torch.randn((k - 1, t, c), generator=self.generator, device=self.device, dtype=self.dtype)
        perturbed = torch.clamp(nominal.unsqueeze(0) + noise * self.noise_scale, self.lower, self.upper)
        return torch.cat([nominal.unsqueeze(0), perturbed], dim=0)

    @staticmethod
    def weights(costs: Tensor, temperature: float) -> Tensor:
        """``softmax(−(S − min S)/λ)``; non-finite costs get weight 0 (uniform if every cost is non-finite)."""
        finite = torch.isfinite(costs)
        if not bool(finite.any()):
            return torch.full_like(costs, 1.0 / costs.numel())
        shifted = torch.where(finite, costs - costs[finite].min(), torch.full_like(costs, float("inf")))
        return torch.softmax(-shifted / temperature, dim=0)

    def command(self, z0: Tensor, cost: TrajectoryCost, beta: float) -> Tensor:
        """One action ``[k]`` for the current mean state ``z0 [n]``; the plan is shifted at the next call."""
        with torch.inference_mode():
            nominal = self.warm_start()
            entries = sigma_entries_of(cost, int(z0.shape[-1]))
            for _ in range(self.cfg.iterations):
                u = self.sample(nominal)
                z, sigma = self.rollout(z0, u, with_sigma=beta != 0, sigma_entries=entries)
                with intra_op_threads(self.cfg.rollout_threads):
                    costs = cost(z, sigma, u, beta)
                    w = self.weights(costs, float(self.cfg.temperature))
                    nominal = torch.einsum("s,stc->tc", w, u)
        # Cloned outside inference mode: plain tensors that callers may use anywhere (autograd included).
        self.plan = nominal.clone()
        self._last = (z0.detach().clone(), cost, beta)
        self._evaluated = None
        self._shift_pending = True
        return self.plan[0].clone()
