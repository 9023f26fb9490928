"""GP-UKF against independent references: the exact Kalman filter (linear-Gaussian) and filterpy's UKF.

Sigma-point convention under test: Wan & van der Merwe scaled points, λ = α²(n + κ) − n, as filterpy's
``MerweScaledSigmaPoints(n, alpha, beta, kappa)`` (whose update re-draws the points from the prediction).
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from filterpy.kalman import MerweScaledSigmaPoints, UnscentedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import FilterConfig
from lvspc_core.filtering.gpukf import GPUKF, Belief
from lvspc_core.filtering.unscented import SigmaWeights, sigma_points, unscented_moments
from lvspc_core.learning.gp import TransitionModel

F64 = torch.float64


pytestmark = pytest.mark.usefixtures("one_torch_thread")


class StateNoise:
    """A hand-written transition model: Q and μ_f as explicit functions of (z, u)."""

    def __init__(self, base: np.ndarray, slope: float = 0.0, offset: float = 0.0) -> None:
        self.base, self.slope, self.offset = torch.as_tensor(base, dtype=F64), slope, offset

    def variance(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.base.to(z.dtype) * (1.0 + self.slope * torch.tanh(z[..., :1]).square())

    def mean_correction(self, z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        return self.offset * torch.sin(z) * u[..., :1]


def test_hand_written_transition_satisfies_protocol() -> None:
    assert isinstance(StateNoise(np.ones(2)), TransitionModel)


def test_sigma_weights_match_filterpy() -> None:
    ref = MerweScaledSigmaPoints(4, alpha=0.3, beta=2.0, kappa=1.0)
    w = SigmaWeights.merwe(4, 0.3, 2.0, 1.0, F64, "cpu")
    np.testing.assert_allclose(w.mean.numpy(), ref.Wm, rtol=1e-13)
    np.testing.assert_allclose(w.cov.numpy(), ref.Wc, rtol=1e-13)
    rng = np.random.default_rng(1)
    a = rng.normal(size=(4, 4))
    cov, mean = a @ a.T + np.eye(4), rng.normal(size=4)
    pts = sigma_points(torch.tensor(mean), torch.tensor(cov), w)
    np.testing.assert_allclose(pts.numpy(), ref.sigma_points(mean, cov), rtol=1e-12, atol=1e-12)
    m, c = unscented_moments(pts, w)
    np.testing.assert_allclose(m.numpy(), mean, atol=1e-12)
    np.testing.assert_allclose(c.numpy(), cov, atol=1e-12)


def _kalman(a, b, q, x, p, us, ys, rs):
    """Textbook Kalman filter with observation C = [I 0] (numpy, float64)."""
    m = ys.shape[1]
    c = np.eye(len(x))[:m]
    means, covs = [], []
    for u, y, r in zip(us, ys, rs, strict=True):
        x = a @ x + b @ u
        p = a @ p @ a.T + np.diag(q)
        s = c @ p @ c.T + np.diag(r)
        k = p @ c.T @ np.linalg.inv(s)
        x = x + k @ (y - c @ x)
        p = (np.eye(len(x)) - k @ c) @ p
        means.append(x)
        covs.append(p)
    return np.array(means), np.array(covs)


@settings(max_examples=12, deadline=None)
@given(
    alpha=st.floats(0.2, 1.0),
    beta=st.floats(0.0, 3.0),
    kappa=st.floats(0.0, 2.0),
    seed=st.integers(0, 10_000),
)
def test_linear_gaussian_equals_kalman_filter(alpha: float, beta: float, kappa: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    n, m, k, steps = 4, 2, 1, 15
    a = np.eye(n) + 0.1 * rng.normal(size=(n, n))
    b = rng.normal(size=(n, k))
    q = rng.uniform(0.01, 0.1, n)
    floor = 1e-3
    cfg = FilterConfig(alpha=alpha, beta=beta, kappa=kappa, process_noise_floor=floor)
    at, bt = torch.tensor(a), torch.tensor(b)
    kf = GPUKF(lambda z, u: z @ at.T + u @ bt.T, m, cfg, StateNoise(q), state_dim=n)
    us = rng.normal(size=(steps, k))
    ys = rng.normal(size=(steps, m))
    rs = rng.uniform(0.01, 0.2, (steps, m))
    x0, p0 = rng.normal(size=n), np.diag(rng.uniform(0.1, 1.0, n))
    ref_means, ref_covs = _kalman(a, b, q + floor, x0, p0, us, ys, rs)
    belief = Belief(torch.tensor(x0), torch.tensor(p0))
    for t in range(steps):
        belief = kf.step(belief, torch.tensor(us[t]), torch.tensor(ys[t]), torch.tensor(rs[t]))
        np.testing.assert_allclose(belief.mean.numpy(), ref_means[t], rtol=0, atol=1e-10)
        np.testing.assert_allclose(belief.cov.numpy(), ref_covs[t], rtol=0, atol=1e-10)


def _pendulum(z, u, dt=0.05, np_=torch):
    """Damped pendulum with torque: z = (θ, θ̇); the observation is θ."""
    th, om = z[..., 0], z[..., 1]
    om_next = om + dt * (-9.81 * np_.sin(th) - 0.3 * om + u[..., 0])
    return np_.stack([th + dt * om_next, om_next], -1)


@pytest.mark.parametrize(("alpha", "beta", "kappa"), [(1.0, 2.0, 0.0), (0.5, 2.0, 1.0), (0.9, 0.0, 2.0)])
def test_nonlinear_matches_filterpy_ukf(alpha: float, beta: float, kappa: float) -> None:
    rng = np.random.default_rng(7)
    n, m, steps, floor = 2, 1, 20, 1e-4
    base = np.array([2e-3, 5e-2])
    transition = StateNoise(base, slope=2.0, offset=0.05)
    cfg = FilterConfig(alpha=alpha, beta=beta, kappa=kappa, process_noise_floor=floor)
    kf = GPUKF(lambda z, u: _pendulum(z, u), m, cfg, transition, state_dim=n)

    points = MerweScaledSigmaPoints(n, alpha=alpha, beta=beta, kappa=kappa)
    u_now = np.zeros(1)

    def fx(x, dt):
        zt, ut = torch.tensor(x), torch.tensor(u_now)
        return (_pendulum(zt, ut) + transition.mean_correction(zt, ut)).numpy()

    ukf = UnscentedKalmanFilter(dim_x=n, dim_z=m, dt=0.05, hx=lambda x: x[:m], fx=fx, points=points)
    mu0, var0, unobserved = np.array([0.8]), np.array([0.01]), 1.5
    belief = kf.initial_belief(torch.tensor(mu0), torch.tensor(var0), unobserved)
    ukf.x = np.array([0.8, 0.0])
    ukf.P = np.diag([0.01, unobserved**2])
    np.testing.assert_allclose(belief.cov.numpy(), ukf.P)

    true = np.array([1.0, 0.0])
    for _ in range(steps):
        u = rng.uniform(-2, 2, 1)
        true = _pendulum(true, u, np_=np) + rng.normal(0, 0.02, 2)
        r = rng.uniform(0.005, 0.05, m)
        y = true[:m] + rng.normal(0, np.sqrt(r))
        u_now[:] = u
        ukf.Q = np.diag(transition.variance(torch.tensor(ukf.x), torch.tensor(u)).numpy() + floor)
        ukf.predict()
        ukf.update(y, R=np.diag(r))
        belief = kf.step(belief, torch.tensor(u), torch.tensor(y), torch.tensor(r))
        np.testing.assert_allclose(belief.mean.numpy(), ukf.x, rtol=0, atol=1e-9)
        np.testing.assert_allclose(belief.cov.numpy(), ukf.P, rtol=0, atol=1e-9)


def test_batched_equals_unbatched() -> None:
    rng = np.random.default_rng(3)
    n, m, batch = 2, 1, (3, 2)
    transition = StateNoise(np.array([1e-3, 2e-2]), slope=1.0, offset=0.1)
    kf = GPUKF(lambda z, u: _pendulum(z, u), m, FilterConfig(alpha=0.7, kappa=1.0), transition, state_dim=n)
    mu0 = torch.tensor(rng.uniform(-1, 1, (*batch, m)))
    var0 = torch.tensor(rng.uniform(0.01, 0.1, (*batch, m)))
    us = torch.tensor(rng.uniform(-2, 2, (6, *batch, 1)))
    ys = torch.tensor(rng.uniform(-1, 1, (6, *batch, m)))
    rs = torch.tensor(rng.uniform(0.01, 0.1, (6, *batch, m)))
    together = kf.initial_belief(mu0, var0, 1.0)
    for t in range(6):
        together = kf.step(together, us[t], ys[t], rs[t])
    for i in range(batch[0]):
        for j in range(batch[1]):
            alone = kf.initial_belief(mu0[i, j], var0[i, j], 1.0)
            for t in range(6):
                alone = kf.step(alone, us[t, i, j], ys[t, i, j], rs[t, i, j])
            torch.testing.assert_close(together.mean[i, j], alone.mean, rtol=0, atol=1e-12)
            torch.testing.assert_close(together.cov[i, j], alone.cov, rtol=0, atol=1e-12)


def test_no_transition_uses_floor_and_simple_model() -> None:
    floor = 0.05
    kf = GPUKF(lambda z, u: 2.0 * z + u, 1, FilterConfig(process_noise_floor=floor), None, state_dim=2)
    belief = Belief(torch.tensor([1.0, -1.0], dtype=F64), torch.diag(torch.tensor([0.1, 0.2], dtype=F64)))
    pred = kf.predict(belief, torch.tensor([0.5], dtype=F64))
    torch.testing.assert_close(pred.mean, torch.tensor([2.5, -1.5], dtype=F64))
    torch.testing.assert_close(pred.cov, torch.diag(torch.tensor([0.4 + floor, 0.8 + floor], dtype=F64)))


def test_initial_belief_layout_and_missing_state_dim() -> None:
    kf = GPUKF(lambda z, u: z, 2, FilterConfig(), None, state_dim=5)
    b = kf.initial_belief(torch.tensor([1.0, 2.0]), torch.tensor([0.1, 0.2]), 3.0)
    torch.testing.assert_close(b.mean, torch.tensor([1.0, 2.0, 0.0, 0.0, 0.0]))
    torch.testing.assert_close(b.cov.diagonal(), torch.tensor([0.1, 0.2, 9.0, 9.0, 9.0]))
    with pytest.raises(ValueError, match="state dimension"):
        GPUKF(lambda z, u: z, 2, FilterConfig()).initial_belief(torch.zeros(2), torch.ones(2), 1.0)
