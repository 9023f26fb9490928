"""The transition GP: its fast paths against gpytorch, its ELBO's gradients, and what a fit learns."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats
import torch

from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.filtering.gpukf import GPUKF
from lvspc_core.learning.gp import TransitionGP, TransitionModel, _Windows, inducing_kl
from lvspc_core.trajectory import Trajectory

F64 = torch.float64
DT = 0.1


pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _random_posterior(n: int, k: int, inducing: int, free_mean: bool, seed: int) -> TransitionGP:
    """A TransitionGP with random (but valid) normalisation, inducing points, kernel and q(γ)."""
    gen = torch.Generator().manual_seed(seed)
    gp = TransitionGP.create(n, k, GPConfig(inducing_points=inducing), free_mean, "cpu", F64)
    d = n + k
    inputs = 2.0 * torch.randn(300, d, generator=gen, dtype=F64) + 1.0
    gp._initialise(inputs, torch.randn(300, n, generator=gen, dtype=F64), gen)
    with torch.no_grad():
        dist = gp.svgp.base_strategy._variational_distribution
        chol = 0.6 * torch.eye(inducing, dtype=F64) + 0.05 * torch.randn(n, inducing, inducing, generator=gen, dtype=F64)
        dist.chol_variational_covar.copy_(chol.tril())
        if free_mean:
            dist.variational_mean.copy_(torch.randn(n, inducing, generator=gen, dtype=F64))
        ls = 0.4 + torch.rand(n, 1, d, generator=gen, dtype=F64)
        gp.svgp.covar_module.base_kernel.lengthscale = ls
        gp.svgp.covar_module.outputscale = 0.1 + torch.rand(n, generator=gen, dtype=F64)
    gp.fitted.fill_(True)
    gp._refresh_cache()
    return gp


def _points(n: int, k: int, count: int, seed: int, dtype: torch.dtype = F64) -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    z = 2.0 * torch.randn(count, n, generator=gen, dtype=F64) + 1.0
    u = 2.0 * torch.randn(count, k, generator=gen, dtype=F64) + 1.0
    return z.to(dtype), u.to(dtype)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exact_fast_variance_equals_gpytorch(seed: int) -> None:
    gp = _random_posterior(3, 2, 40, free_mean=True, seed=seed)
    z, u = _points(3, 2, 5000, seed + 10)  # > one chunk, so the chunked path is covered
    fast, ref = gp.variance_exact(z, u), gp.gpytorch_variance(z, u)
    assert fast.shape == (5000, 3)
    torch.testing.assert_close(fast, ref, rtol=0, atol=1e-6)
    assert (ref.amax(0) - ref.amin(0)).min() > 0.05  # the posterior is not flat: the comparison has teeth
    torch.testing.assert_close(gp.mean_correction(z, u), gp.gpytorch_mean(z, u), rtol=0, atol=1e-6)


def test_float32_fast_variance_close_to_float64() -> None:
    gp = _random_posterior(3, 2, 40, free_mean=False, seed=4)
    z, u = _points(3, 2, 2000, 5)
    ref = gp.variance_exact(z, u)
    fast32 = gp.variance_exact(z.float(), u.float())
    assert fast32.dtype == torch.float32
    assert ((fast32.double() - ref).abs() / ref).max() < 1e-3


def test_lowrank_full_rank_is_exact_and_truncation_within_bound() -> None:
    gp = _random_posterior(2, 1, 30, free_mean=False, seed=6)
    z, u = _points(2, 1, 1000, 7)
    exact = gp.variance_exact(z, u)
    torch.testing.assert_close(gp.variance_lowrank(z, u, 30), exact, rtol=0, atol=1e-10)
    for rank in (2, 8, 16):
        err = (gp.variance_lowrank(z, u, rank) - exact).abs().amax(0)
        bound = gp.lowrank_error_bound(rank)
        assert torch.all(err <= bound + 1e-12), (rank, err, bound)
        assert err.max() > 0  # truncation really drops something
    lowrank_cfg = TransitionGP.create(2, 1, GPConfig(inducing_points=30, fast_variance="lowrank", lowrank_rank=8), False, "cpu", F64)
    lowrank_cfg.load_state_dict(gp.state_dict())
    torch.testing.assert_close(lowrank_cfg.variance(z, u), gp.variance_lowrank(z, u, 8))


def test_selected_outputs_are_the_full_variances_columns() -> None:
    """``outputs`` computes only those GPs, in the order asked, on both fast paths (MPPI's σ entries)."""
    gp = _random_posterior(4, 1, 30, free_mean=True, seed=11)
    z, u = _points(4, 1, 600, 12)
    for full, part in (
        (gp.variance(z, u), gp.variance(z, u, outputs=(3, 0))),
        (gp.variance_lowrank(z, u, 8), gp.variance_lowrank(z, u, 8, outputs=(3, 0))),
    ):
        assert part.shape == (600, 2)
        torch.testing.assert_close(part, full[:, [3, 0]], rtol=1e-12, atol=1e-14)
    torch.testing.assert_close(gp.variance(z.float(), u.float(), outputs=[1]), gp.variance(z, u)[:, [1]].float(), rtol=1e-3, atol=1e-6)


def test_inducing_kl_equals_gpytorch() -> None:
    gp = _random_posterior(3, 1, 20, free_mean=True, seed=8)
    gp.svgp.train()
    ref = gp.svgp.variational_strategy.base_variational_strategy.kl_divergence()
    torch.testing.assert_close(inducing_kl(gp.svgp), ref, rtol=1e-10, atol=1e-10)


def test_state_dict_round_trip_and_unfitted_error() -> None:
    gp = _random_posterior(2, 1, 16, free_mean=True, seed=9)
    z, u = _points(2, 1, 50, 10)
    fresh = TransitionGP.create(2, 1, GPConfig(inducing_points=16), True, "cpu", F64)
    with pytest.raises(RuntimeError, match="fit"):
        fresh.variance(z, u)
    fresh.load_state_dict(gp.state_dict())
    torch.testing.assert_close(fresh.variance(z, u), gp.variance(z, u), rtol=0, atol=0)
    torch.testing.assert_close(fresh.mean_correction(z, u), gp.mean_correction(z, u), rtol=0, atol=0)
    assert not fresh.svgp.training  # restored to predict, as fit() leaves a GP
    assert isinstance(fresh, TransitionModel)


def test_windows_cover_every_transition_once_padded() -> None:
    trajs = [Trajectory(np.arange(7.0)[:, None], np.ones((7, 1)), np.arange(7.0)[:, None]), _traj(1)]
    w = _Windows.cut(trajs, 3, torch.device("cpu"))
    # 7 steps → windows [0..2], [2..4], [4..6]: 6 transitions; the 1-step trajectory is dropped
    assert w.mu_y.shape == (3, 3, 1) and w.transitions == 6
    assert w.mu_y[:, :, 0].tolist() == [[0, 1, 2], [2, 3, 4], [4, 5, 6]]
    w = _Windows.cut(trajs[:1], 4, torch.device("cpu"))
    assert w.mask.tolist() == [[True] * 4, [True] * 4]
    assert w.mu_y[1, :, 0].tolist() == [3, 4, 5, 6]


def _traj(steps: int) -> Trajectory:
    return Trajectory(np.zeros((steps, 1)), np.ones((steps, 1)), np.zeros((steps, 1)))


def _one_d(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Simple model: z' = z + dt·u."""
    return z + DT * u


def _region_data(seed: int, noise: float, bias: float) -> list[Trajectory]:
    """The true system is the simple model plus N(bias, noise²) only where z > 0; σʸ = 0.01 is known."""
    rng = np.random.default_rng(seed)
    trajs = []
    for _ in range(10):
        z, mus, us = rng.uniform(-1, 1), [], []
        for _ in range(30):
            u = float(np.clip(-3 * z + rng.normal(0, 3.0), -5, 5))
            mus.append([z + rng.normal(0, 0.01)])
            us.append([u])
            z = z + DT * u + ((bias + rng.normal(0, noise)) if z > 0 else 0.0)
        trajs.append(Trajectory(np.array(mus), np.full((30, 1), 1e-4), np.array(us)))
    return trajs


def _fit(free_mean: bool, trajs: list[Trajectory], iterations: int) -> tuple[TransitionGP, dict]:
    cfg = GPConfig(inducing_points=24, iterations=iterations, window=15, batch_windows=16, observation_samples=2)
    gp = TransitionGP.create(1, 1, cfg, free_mean, "cpu", F64)
    stats = gp.fit(trajs, _one_d, FilterConfig(), 1.0, torch.Generator().manual_seed(0))
    return gp, stats


def _grid() -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    z = torch.linspace(-1, 1, 81, dtype=F64).repeat_interleave(9)[:, None]
    u = torch.linspace(-3, 3, 9, dtype=F64).repeat(81)[:, None]
    return z, u, z[:, 0]


@pytest.fixture(scope="module")
def zero_mean_fit() -> tuple[TransitionGP, dict]:
    return _fit(False, _region_data(0, noise=0.05, bias=0.0), iterations=60)


def test_learned_q_is_larger_where_the_simple_model_is_wrong(zero_mean_fit) -> None:
    gp, stats = zero_mean_fit
    z, u, x = _grid()
    q = gp.variance(z, u)[:, 0]
    inside, outside = q[x > 0.2].mean(), q[x < -0.2].mean()
    assert inside >= 3.0 * outside, (float(inside), float(outside))
    assert stats["loss_final"] < stats["loss_initial"]
    torch.testing.assert_close(gp.variance(z, u), gp.gpytorch_variance(z, u), rtol=0, atol=1e-6)


def test_zero_mean_variant_stays_exactly_zero(zero_mean_fit) -> None:
    gp, _ = zero_mean_fit
    z, u, _ = _grid()
    assert torch.count_nonzero(gp.mean_correction(z, u)) == 0
    assert torch.count_nonzero(gp.svgp.base_strategy._variational_distribution.variational_mean) == 0
    assert torch.count_nonzero(gp.gpytorch_mean(z, u)) == 0


def test_free_mean_variant_learns_the_bias() -> None:
    gp, _ = _fit(True, _region_data(1, noise=0.01, bias=0.05), iterations=60)
    z, u, x = _grid()
    mu = gp.mean_correction(z, u)[:, 0]
    assert mu[x > 0.3].mean() > 0.015  # the true bias there is +0.05 per step
    assert mu[x > 0.3].mean() > 3.0 * mu[x < -0.3].abs().mean()
    torch.testing.assert_close(mu, gp.gpytorch_mean(z, u)[:, 0], rtol=0, atol=1e-6)


@pytest.mark.parametrize("objective", ["_negative_elbo", "_negative_marginal"])
def test_objective_gradient_matches_finite_differences(objective: str) -> None:
    """Gradients flow through the GP-UKF into Q: autograd vs central differences of each objective."""
    gp = _random_posterior(1, 1, 8, free_mean=True, seed=11)
    data = _Windows.cut(_region_data(2, 0.05, 0.02)[:1], 10, torch.device("cpu")).take(torch.arange(2))
    eps = torch.randn(1, *data.mu_y.shape, generator=torch.Generator().manual_seed(3), dtype=F64)
    kf = GPUKF(_one_d, 1, FilterConfig(), None, state_dim=1)
    gp.svgp.train()

    def loss() -> torch.Tensor:
        if objective == "_negative_marginal":
            return gp._negative_marginal(kf, data, 1.0, 100)
        return gp._negative_elbo(kf, data, eps, 1.0, 100)

    params = [
        gp.svgp.covar_module.raw_outputscale,
        gp.svgp.covar_module.base_kernel.raw_lengthscale,
        gp.svgp.base_strategy._variational_distribution.variational_mean,
    ]
    gp.svgp.zero_grad()
    loss().backward()
    for p in params:
        flat = p.data.view(-1)
        for i in range(min(2, flat.numel())):
            old = float(flat[i])
            with torch.no_grad():
                flat[i] = old + 1e-6
                up = float(loss())
                flat[i] = old - 1e-6
                down = float(loss())
                flat[i] = old
            numeric = (up - down) / 2e-6
            assert abs(p.grad.view(-1)[i] - numeric) <= 1e-5 * max(1.0, abs(numeric)), (p.shape, i)


def test_marginal_objective_equals_the_kalman_likelihood() -> None:
    """On a linear-Gaussian model with constant Q the objective is −log N(μʸ_2:W | μʸ_1) in closed (batch) form."""
    gp = _random_posterior(1, 1, 8, free_mean=False, seed=5)
    with torch.no_grad():  # lengthscales far beyond the data: Q(z, u) is one constant
        gp.svgp.covar_module.base_kernel.lengthscale = torch.full((1, 1, 2), 1e5, dtype=F64)
    gp._refresh_cache()
    data = _Windows.cut(_region_data(3, 0.05, 0.0)[:2], 8, torch.device("cpu")).take(torch.arange(3))
    assert bool(data.mask.all())
    kf = GPUKF(_one_d, 1, FilterConfig(), None, state_dim=1)
    with torch.no_grad():
        got = float(gp._negative_marginal(kf, data, 1.0, 100))

    q = float(gp.variance(torch.zeros(1, 1, dtype=F64), torch.zeros(1, 1, dtype=F64))[0, 0]) + FilterConfig().process_noise_floor
    y = data.mu_y[..., 0].numpy()  # [B, W]
    r = data.var_y[..., 0].numpy()
    u = data.u[..., 0].numpy()
    total, count = 0.0, 0
    for b in range(y.shape[0]):
        # z_1 ~ N(y_1, r_1) (the filter's first belief), z_t = z_1 + DT·Σu + Σw, y_t = z_t + v_t
        mean = y[b, 0] + DT * np.cumsum(u[b, :-1])
        steps = np.arange(1, y.shape[1])
        cov = r[b, 0] + q * np.minimum.outer(steps, steps) + np.diag(r[b, 1:])
        total += scipy.stats.multivariate_normal(mean, cov).logpdf(y[b, 1:])
        count += len(steps)
    want = -total / count + float(inducing_kl(gp.svgp).sum().detach()) / 100
    assert got == pytest.approx(want, rel=1e-7, abs=1e-9)


def _double_integrator(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Simple model: position p observed, velocity v not; p' = p + dt·v, v' = v + dt·u."""
    return torch.stack([z[..., 0] + DT * z[..., 1], z[..., 1] + DT * u[..., 0]], dim=-1)


@pytest.mark.parametrize("observation_std", [0.01, 0.05])
def test_marginal_objective_recovers_q_on_an_unobserved_state(observation_std: float) -> None:
    """True system: the double integrator plus N(0, 0.05²) on the unobserved velocity only, observed with
    the noise the ensemble reports (σʸ). The marginal objective learns √Q_v ≈ 0.05 and leaves Q_p near the
    floor, also when σʸ is as large as the velocity noise: σʸ is observation noise, not model error. (Averaged
    over samples of y, it learned √Q_p ≈ σʸ and √Q_v ≈ 0.1 at σʸ = 0.05; the filtering ELBO, measured the same
    way at σʸ = 0.01, √Q_v ≈ 0.3-0.45, growing with iterations: docs/results/tether.md.)"""
    rng = np.random.default_rng(0)
    trajs = []
    for _ in range(10):
        p, v, mus, us = rng.uniform(-1, 1), 0.0, [], []
        for _ in range(30):
            u = float(np.clip(-3 * p - 2 * v + rng.normal(0, 2.0), -5, 5))
            mus.append([p + rng.normal(0, observation_std)])
            us.append([u])
            p, v = p + DT * v, v + DT * u + rng.normal(0, 0.05)
        trajs.append(Trajectory(np.array(mus), np.full((30, 1), observation_std**2), np.array(us)))
    cfg = GPConfig(inducing_points=24, iterations=300, window=15, batch_windows=16)
    assert cfg.objective == "marginal"
    gp = TransitionGP.create(2, 1, cfg, False, "cpu", F64)
    gp.fit(trajs, _double_integrator, FilterConfig(), 1.0, torch.Generator().manual_seed(0))
    z = 0.5 * torch.randn(500, 2, generator=torch.Generator().manual_seed(1), dtype=F64)
    u = torch.randn(500, 1, generator=torch.Generator().manual_seed(2), dtype=F64)
    std = gp.variance(z, u).mean(0).sqrt()
    assert 0.05 / 1.5 < float(std[1]) < 0.05 * 1.5, std
    assert float(std[0]) < 0.6 * observation_std + 0.005, std  # no noise on p: Q_p well below σʸ
