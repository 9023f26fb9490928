"""MPPI against problems whose answer is known independently (LQR, symmetry, a two-stage task)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import MPPIConfig
from lvspc_core.control import MPPI

DT = 0.1
DTYPE = torch.float64


def double_integrator(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    p, v = z[..., 0], z[..., 1]
    return torch.stack([p + DT * v, v + DT * u[..., 0]], dim=-1)


def single_integrator(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    return z + DT * u


class QuadraticCost:
    """Σ_t z_tᵀ Q z_t + r u_t²: the finite-horizon LQR objective on the states after each action."""

    def __init__(self, q: tuple[float, float], r: float) -> None:
        self.q = torch.tensor(q, dtype=DTYPE)
        self.r = r

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        return (z**2 * self.q).sum(dim=(-1, -2)) + self.r * (u**2).sum(dim=(-1, -2))


def lqr_plan(z0: np.ndarray, horizon: int, q: tuple[float, float], r: float) -> tuple[np.ndarray, float]:
    """Exact finite-horizon optimum by least squares on the stacked linear dynamics z = G z0 + H U."""
    a = np.array([[1.0, DT], [0.0, 1.0]])
    b = np.array([[0.0], [DT]])
    g = np.zeros((horizon * 2, 2))
    h = np.zeros((horizon * 2, horizon))
    power = np.eye(2)
    for t in range(horizon):
        power = a @ power
        g[2 * t : 2 * t + 2] = power
        for s in range(t + 1):
            h[2 * t : 2 * t + 2, s : s + 1] = np.linalg.matrix_power(a, t - s) @ b
    w = np.sqrt(np.tile(q, horizon))
    lhs = np.vstack([w[:, None] * h, np.sqrt(r) * np.eye(horizon)])
    rhs = np.concatenate([-(w * (g @ z0)), np.zeros(horizon)])
    plan, *_ = np.linalg.lstsq(lhs, rhs, rcond=None)
    z = g @ z0 + h @ plan
    cost = float(np.sum(np.tile(q, horizon) * z**2) + r * np.sum(plan**2))
    return plan, cost


def make(cfg: MPPIConfig, dynamics=double_integrator, lower=(-3.0,), upper=(3.0,), seed: int = 0, transition=None) -> MPPI:
    """MPPI on a test problem; λ = 1 unless the test gives one (these costs are O(1) per step)."""
    gen = torch.Generator().manual_seed(seed)
    if cfg.temperature is None:
        cfg = cfg.model_copy(update={"temperature": 1.0})
    return MPPI(dynamics, lower, upper, cfg, gen, "cpu", DTYPE, transition=transition)


def test_a_missing_temperature_is_refused_with_where_to_get_it() -> None:
    with pytest.raises(ValueError, match="TaskCostSpec.temperature"):
        MPPI(double_integrator, (-1.0,), (1.0,), MPPIConfig(), torch.Generator(), "cpu", DTYPE)


def test_reaches_lqr_optimum_on_double_integrator() -> None:
    q, r, horizon = (1.0, 0.1), 0.2, 20
    z0 = np.array([1.0, 0.0])
    plan_star, cost_star = lqr_plan(z0, horizon, q, r)
    assert np.abs(plan_star).max() < 3.0  # the unconstrained optimum is feasible, so LQR is the true optimum
    cfg = MPPIConfig(samples=1000, horizon=horizon, temperature=0.05, noise_std=0.1, iterations=30)
    mppi = make(cfg)
    cost = QuadraticCost(q, r)
    action = mppi.command(torch.tensor(z0, dtype=DTYPE), cost, beta=0.0)
    assert mppi.last_cost >= cost_star - 1e-9
    assert mppi.last_cost <= 1.03 * cost_star
    assert float(action[0]) == pytest.approx(plan_star[0], abs=0.05 * abs(plan_star[0]))
    # The plan's recorded cost is the cost of its own mean rollout.
    z = mppi.last_rollout[1:].unsqueeze(0)
    assert float(cost(z, torch.zeros_like(z), mppi.plan.unsqueeze(0), 0.0)[0]) == pytest.approx(mppi.last_cost)


def test_closed_loop_matches_lqr_cost_to_go() -> None:
    """Receding horizon with warm start: each command's plan cost stays within a few % of LQR's from there."""
    q, r, horizon = (1.0, 0.1), 0.2, 20
    cfg = MPPIConfig(samples=1000, horizon=horizon, temperature=0.05, noise_std=0.1, iterations=5)
    mppi = make(cfg, seed=3)
    cost = QuadraticCost(q, r)
    z = torch.tensor([1.0, 0.0], dtype=DTYPE)
    for step in range(8):
        u = mppi.command(z, cost, 0.0)
        _, cost_star = lqr_plan(z.numpy(), horizon, q, r)
        if step >= 2:  # after a couple of warm-started commands
            assert mppi.last_cost <= 1.05 * cost_star
        z = double_integrator(z, u)


def test_samples_respect_bounds_and_cost_sees_states_after_each_action() -> None:
    seen: dict[str, torch.Tensor] = {}

    def recording(z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        seen.update(z=z.clone(), sigma=sigma.clone(), u=u.clone())
        return (z[..., 0] - 5.0).abs().sum(-1)

    cfg = MPPIConfig(samples=64, horizon=7, temperature=1.0, noise_std=2.0)  # noise far beyond the bounds
    mppi = make(cfg, lower=(-0.5,), upper=(1.5,))
    z0 = torch.tensor([0.3, -0.2], dtype=DTYPE)
    action = mppi.command(z0, recording, 0.0)
    assert seen["u"].shape == (64, 7, 1)  # one evaluation of all K samples, nominal included
    plan_cost = mppi.last_cost
    torch.testing.assert_close(seen["u"][0], mppi.plan)
    assert plan_cost == pytest.approx(float(recording(seen["z"], seen["sigma"], seen["u"], 0.0)[0]))
    assert seen["u"].shape == (1, 7, 1)  # the plan's own evaluation happens only when asked for
    mppi.reset()
    seen.clear()
    sampled: list[torch.Tensor] = []

    def keep_first(z, sigma, u, beta):
        if not sampled:
            sampled.extend([z.clone(), sigma.clone(), u.clone()])
        return recording(z, sigma, u, beta)

    action = mppi.command(z0, keep_first, 0.0)
    z, sigma, u = sampled
    assert z.shape == (64, 7, 2) and u.shape == (64, 7, 1)
    assert float(u.min()) >= -0.5 and float(u.max()) <= 1.5
    assert float(u.min()) == -0.5 and float(u.max()) == 1.5  # the clamp was active
    assert torch.all(u[0] == 0.0)  # sample 0 is the nominal plan (zeros after reset)
    assert torch.all(sigma == 0.0)  # no transition model → σ = 0
    # z[:, t] is the state after applying u[:, 0..t], computed independently here.
    state = z0.expand(64, 2)
    for t in range(7):
        state = double_integrator(state, u[:, t])
        torch.testing.assert_close(z[:, t], state)
    assert -0.5 <= float(action) <= 1.5
    assert float(mppi.plan.min()) >= -0.5 and float(mppi.plan.max()) <= 1.5
    assert mppi.last_rollout.shape == (8, 2)
    torch.testing.assert_close(mppi.last_rollout[0], z0)


def test_warm_start_shifts_the_plan() -> None:
    cfg = MPPIConfig(samples=1, horizon=5)  # only the nominal sample: the plan is just shifted
    mppi = make(cfg)
    torch.testing.assert_close(mppi.plan, torch.zeros(5, 1, dtype=DTYPE))
    mppi.plan = torch.arange(1.0, 6.0, dtype=DTYPE).reshape(5, 1) / 10
    cost = QuadraticCost((1.0, 0.0), 0.0)
    z = torch.zeros(2, dtype=DTYPE)
    actions = [float(mppi.command(z, cost, 0.0)) for _ in range(6)]
    assert actions == pytest.approx([0.1, 0.2, 0.3, 0.4, 0.5, 0.0])
    # With many samples, the next nominal plan is the optimised one shifted, padded with the reset action.
    cfg = MPPIConfig(samples=200, horizon=5)
    mppi = make(cfg)
    mppi.command(torch.tensor([1.0, 0.0], dtype=DTYPE), cost, 0.0)
    expected = torch.cat([mppi.plan[1:], torch.zeros(1, 1, dtype=DTYPE)])
    torch.testing.assert_close(mppi.warm_start(), expected)
    mppi.reset()
    torch.testing.assert_close(mppi.warm_start(), torch.zeros(5, 1, dtype=DTYPE))


def test_reset_action_is_zero_or_nearest_bound() -> None:
    mppi = make(MPPIConfig(samples=4, horizon=3), lower=(0.5,), upper=(2.0,))
    torch.testing.assert_close(mppi.plan, torch.full((3, 1), 0.5, dtype=DTYPE))


def test_same_seed_same_commands_other_seed_differs() -> None:
    cfg = MPPIConfig(samples=100, horizon=10)
    cost = QuadraticCost((1.0, 0.1), 0.01)

    def run(seed: int) -> list[float]:
        mppi = make(cfg, seed=seed)
        z = torch.tensor([1.0, 0.0], dtype=DTYPE)
        out = []
        for _ in range(4):
            u = mppi.command(z, cost, 0.0)
            out.append(float(u))
            z = double_integrator(z, u)
        return out

    assert run(7) == run(7)
    assert run(7) != run(8)


class SideVariance:
    """A fake GP: large variance on one side of x = 0, none on the other; zero mean correction."""

    def __init__(self, side: float) -> None:
        self.side = side
        self.calls: list[int] = []

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(z)

    def variance(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        self.calls.append(z.shape[0])
        return torch.where(z * self.side > 0, 4.0, 0.0).to(z)


class TwoGoals:
    """Symmetric goals at x = ±1 plus β·Σσ: only the uncertainty term breaks the tie."""

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        x = z[..., 0]
        goal = torch.minimum((x - 1.0) ** 2, (x + 1.0) ** 2)
        return (goal + beta * sigma[..., 0]).sum(-1)


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_uncertainty_penalty_steers_away_from_high_variance(side: float) -> None:
    cfg = MPPIConfig(samples=500, horizon=15, temperature=0.5, noise_std=0.5, iterations=3)
    transition = SideVariance(side)
    mppi = make(cfg, dynamics=single_integrator, lower=(-2.0,), upper=(2.0,), transition=transition)
    z = torch.tensor([0.05 * side], dtype=DTYPE)  # start slightly on the risky side
    action = mppi.command(z, TwoGoals(), beta=2.0)
    assert float(action) * side < -0.5  # heads firmly for the goal on the safe side
    assert float(mppi.last_rollout[-1, 0]) * side == pytest.approx(-1.0, abs=0.2)
    assert float(mppi.last_sigma[0, 0]) == pytest.approx(2.0)  # the first transition leaves the risky side …
    assert float(mppi.last_sigma[2:].abs().max()) == 0.0  # … and the plan never returns to it
    # The variance is evaluated once per rollout on all K·T flat points, not step by step.
    assert transition.calls[:3] == [500 * 15] * 3
    # Without the penalty, the state starting on the "risky" side simply takes the nearer goal.
    mppi = make(cfg, dynamics=single_integrator, lower=(-2.0,), upper=(2.0,), transition=SideVariance(side))
    assert float(mppi.command(z, TwoGoals(), beta=0.0)) * side > 0.5


class QuadraticVariance:
    """variance = z², mean correction = a constant drift: both checkable by hand."""

    def __init__(self, drift: float) -> None:
        self.drift = drift

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.full_like(z, self.drift)

    def variance(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return z**2


@settings(max_examples=25, deadline=None)
@given(
    z0=st.floats(-2, 2),
    drift=st.floats(-0.5, 0.5),
    actions=st.lists(st.floats(-1, 1), min_size=1, max_size=6),
)
def test_rollout_adds_mean_correction_and_records_one_step_std(z0: float, drift: float, actions: list[float]) -> None:
    steps = len(actions)
    mppi = make(MPPIConfig(samples=2, horizon=steps), dynamics=single_integrator, transition=QuadraticVariance(drift))
    u = torch.tensor(actions, dtype=DTYPE).reshape(1, steps, 1)
    z, sigma = mppi.rollout(torch.tensor([z0], dtype=DTYPE), u)
    state, states, stds = z0, [], []
    for a in actions:
        stds.append(abs(state))  # σ of the transition out of the state *before* the action
        state = state + DT * a + drift
        states.append(state)
    np.testing.assert_allclose(z[0, :, 0].numpy(), states, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(sigma[0, :, 0].numpy(), stds, rtol=1e-12, atol=1e-12)


class VisitThenReturn:
    """Goal memory δ_g: pay 1 + |x − A| per step until A was reached at an earlier step, then ½|x − B|.

    No memoryless cost can express "visit A, then go to B"; MPPI must hand the cost whole trajectories.
    """

    a, b, radius = 1.0, -0.5, 0.05

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        x = z[..., 0]
        reached = (x - self.a).abs() < self.radius
        before = torch.cumsum(reached.to(x.dtype), dim=-1) - reached.to(x.dtype)  # reached at an earlier step
        delta_g = (before == 0).to(x.dtype)
        return (delta_g * (1.0 + (x - self.a).abs()) + (1 - delta_g) * 0.5 * (x - self.b).abs()).sum(-1)


def test_non_memoryless_goal_cost_visits_then_returns() -> None:
    cfg = MPPIConfig(samples=1000, horizon=30, temperature=0.1, noise_std=0.5, iterations=8)
    mppi = make(cfg, dynamics=single_integrator, lower=(-2.0,), upper=(2.0,))
    mppi.command(torch.zeros(1, dtype=DTYPE), VisitThenReturn(), 0.0)
    x = mppi.last_rollout[:, 0]
    first = int(torch.nonzero((x - 1.0).abs() < 0.05)[0])  # the plan does visit A, at full speed …
    assert first <= 7
    tail = x[-10:]  # … then heads to B and stays around it (MPPI's averaged plan is a little noisy)
    assert float(tail.mean()) == pytest.approx(-0.5, abs=0.1)
    assert float((tail + 0.5).abs().max()) < 0.25


def test_weights_are_softmax_and_ignore_non_finite_costs() -> None:
    costs = torch.tensor([3.0, 1.0, float("nan"), 2.0, float("inf")], dtype=DTYPE)
    w = MPPI.weights(costs, temperature=0.5)
    ref = np.exp(-np.array([3.0, 1.0, 2.0]) / 0.5)
    ref /= ref.sum()
    np.testing.assert_allclose(w[[0, 1, 3]].numpy(), ref, rtol=1e-12)
    assert float(w[2]) == 0.0 and float(w[4]) == 0.0
    torch.testing.assert_close(MPPI.weights(torch.full((4,), float("nan"), dtype=DTYPE), 1.0), torch.full((4,), 0.25, dtype=DTYPE))
    # Shifting by min S keeps huge costs from underflowing every weight to zero.
    big = MPPI.weights(torch.tensor([1e6, 1e6 + 1.0], dtype=DTYPE), 1.0)
    np.testing.assert_allclose(big.numpy(), [1 / (1 + np.exp(-1.0)), np.exp(-1.0) / (1 + np.exp(-1.0))])


@pytest.mark.parametrize("stride", [2, 3, 5, 7])
def test_variance_stride_interpolates_between_evaluated_steps(stride: int) -> None:
    """σ is exact at steps 0, s, 2s, … and the last, and np.interp of those in between."""
    actions = torch.linspace(-1, 1, 7, dtype=DTYPE).reshape(1, 7, 1)
    cfg = MPPIConfig(samples=2, horizon=7)
    exact = make(cfg, dynamics=single_integrator, transition=QuadraticVariance(0.1))
    strided = make(cfg.model_copy(update={"variance_stride": stride}), dynamics=single_integrator, transition=QuadraticVariance(0.1))
    z_exact, s_exact = exact.rollout(torch.tensor([0.3], dtype=DTYPE), actions)
    z_strided, s_strided = strided.rollout(torch.tensor([0.3], dtype=DTYPE), actions)
    torch.testing.assert_close(z_strided, z_exact)
    knots = sorted(set(range(0, 7, stride)) | {6})
    reference = np.interp(np.arange(7), knots, s_exact[0, knots, 0].numpy())
    np.testing.assert_allclose(s_strided[0, :, 0].numpy(), reference, rtol=1e-12)
    assert not torch.equal(s_strided, s_exact)


def test_variance_stride_is_exact_when_sigma_is_linear_in_time() -> None:
    """Constant action, no drift: z and σ = |z| grow linearly, so interpolation loses nothing."""
    actions = torch.full((1, 9, 1), 0.5, dtype=DTYPE)
    cfg = MPPIConfig(samples=2, horizon=9)
    exact = make(cfg, dynamics=single_integrator, transition=QuadraticVariance(0.0))
    strided = make(cfg.model_copy(update={"variance_stride": 4}), dynamics=single_integrator, transition=QuadraticVariance(0.0))
    _, s_exact = exact.rollout(torch.tensor([0.2], dtype=DTYPE), actions)
    _, s_strided = strided.rollout(torch.tensor([0.2], dtype=DTYPE), actions)
    torch.testing.assert_close(s_strided, s_exact, rtol=1e-12, atol=1e-14)


class PerOutputVariance:
    """variance_i = (i + 1)·z₀², per output; records which outputs each call asked for."""

    def __init__(self) -> None:
        self.asked: list[tuple[int, ...] | None] = []

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return torch.zeros_like(z)

    def variance(self, z: torch.Tensor, u: torch.Tensor, outputs=None) -> torch.Tensor:
        self.asked.append(None if outputs is None else tuple(outputs))
        full = z[:, :1] ** 2 * torch.arange(1, z.shape[-1] + 1, dtype=z.dtype)
        return full if outputs is None else full[:, list(outputs)]


class PositionUncertaintyCost(QuadraticCost):
    """The LQR cost plus β·σ of the position (entry 0) only; ``declare`` sets ``sigma_entries`` on the instance."""

    def __init__(self, declare: bool) -> None:
        super().__init__(q=(1.0, 0.1), r=0.01)
        self.sigmas: list[torch.Tensor] = []
        if declare:
            self.sigma_entries = (0,)

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        self.sigmas.append(sigma)
        return super().__call__(z, sigma, u, beta) + beta * sigma[..., 0].sum(-1)


def test_declared_sigma_entries_compute_only_those_outputs_and_change_nothing_else() -> None:
    cfg = MPPIConfig(samples=64, horizon=6, iterations=2)
    plans = {}
    for declare in (False, True):
        transition, cost = PerOutputVariance(), PositionUncertaintyCost(declare)
        mppi = make(cfg, transition=transition)
        z0 = torch.tensor([0.8, -0.2], dtype=DTYPE)
        plans[declare] = [mppi.command(z0, cost, beta=3.0) for _ in range(2)]
        assert transition.asked == [(0,) if declare else None] * 4
        sigma = cost.sigmas[-1]
        assert bool(torch.isfinite(sigma[..., 0]).all())
        assert bool(torch.isnan(sigma[..., 1]).all()) == declare  # undeclared entries are NaN, not a silent 0
        assert bool(torch.isfinite(mppi.last_sigma).all())  # the recorded plan's σ (videos) has every entry
    torch.testing.assert_close(torch.stack(plans[True]), torch.stack(plans[False]), rtol=0, atol=0)


@pytest.mark.parametrize("entries", [(), (2,), (0, 0), (0.0,)])
def test_invalid_sigma_entries_name_the_cost_and_the_rule(entries: tuple) -> None:
    cost = PositionUncertaintyCost(declare=False)
    cost.sigma_entries = entries
    with pytest.raises(ValueError, match=r"PositionUncertaintyCost\.sigma_entries .* distinct state indices in \[0, 2\)"):
        make(MPPIConfig(samples=8, horizon=3), transition=PerOutputVariance()).command(torch.zeros(2, dtype=DTYPE), cost, 1.0)


def test_zero_beta_skips_the_variance() -> None:
    class Counting(QuadraticVariance):
        calls = 0

        def variance(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
            Counting.calls += 1
            return super().variance(z, u)

    mppi = make(MPPIConfig(samples=8, horizon=4), transition=Counting(0.0))
    cost = QuadraticCost(q=(1.0, 0.1), r=0.01)
    mppi.command(torch.zeros(2, dtype=DTYPE), cost, beta=0.0)
    assert Counting.calls == 0
    mppi.command(torch.zeros(2, dtype=DTYPE), cost, beta=1.0)
    assert Counting.calls == 1


def test_rollout_runs_on_rollout_threads_and_variance_on_torchs_setting() -> None:
    """The mean rollout and the cost on ``rollout_threads``; the GP variance (a matmul) on torch's own setting."""
    seen: dict[str, set[int]] = {"dynamics": set(), "variance": set(), "cost": set()}

    def dynamics(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        seen["dynamics"].add(torch.get_num_threads())
        return single_integrator(z, u)

    class Variance(QuadraticVariance):
        def variance(self, z: torch.Tensor, u: torch.Tensor, outputs=None) -> torch.Tensor:
            seen["variance"].add(torch.get_num_threads())
            return super().variance(z, u)

    class Cost(QuadraticCost):
        def __call__(self, z, sigma, u, beta):
            seen["cost"].add(torch.get_num_threads())
            return super().__call__(z, sigma, u, beta)

    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        mppi = make(MPPIConfig(samples=8, horizon=4, rollout_threads=1), dynamics=dynamics, transition=Variance(0.0))
        mppi.command(torch.tensor([0.5], dtype=DTYPE), Cost((1.0,), 0.1), beta=1.0)
        assert seen == {"dynamics": {1}, "variance": {2}, "cost": {1}}
        assert torch.get_num_threads() == 2
    finally:
        torch.set_num_threads(before)
