"""System identification: recovers known cart-pole parameters, ignores uncertain windows, windows are exact."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
import scipy.stats
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import SysIdConfig
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.contracts.specs import SimpleModel
from lvspc_core.learning.sysid import SysIdResult, identify, likelihood_ratio_p_value, select_windows, split_windows
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory

RHO_TRUE = np.array([1.6, 0.35, 0.4])  # [mass_cart, mass_pole, angular_damping], away from the nominal
NOISE = 0.01  # 1 cm observation noise, reported by the "ensemble" as its σʸ
CFG = SysIdConfig(window=20, uncertainty_threshold=0.05, max_iterations=100)


@pytest.fixture(scope="module")
def cartpole() -> SimpleModel:
    return load_plugins().model("cartpole")


def synthetic(
    model: SimpleModel, rng: np.random.Generator, count: int, steps: int, rho: np.ndarray, noise: float, sigma: float
) -> list[Trajectory]:
    """Rollouts of the model under its own random actions; y = C z + noise, reported σʸ = ``sigma``."""
    dyn = SymbolicDynamics.from_model(model)
    z0, u = model.sample_rollout_inputs(rng, count, steps)
    z = dyn.rollout(torch.tensor(z0), torch.tensor(u), torch.tensor(rho)).numpy()[:, :steps]
    m = model.observation_dim
    out = []
    for i in range(count):
        y = z[i, :, :m] + noise * rng.standard_normal((steps, m))
        out.append(Trajectory(y, np.full_like(y, sigma**2), u[i]))
    return out


@pytest.fixture(scope="module")
def clean(cartpole: SimpleModel) -> list[Trajectory]:
    return synthetic(cartpole, np.random.default_rng(0), 8, 58, RHO_TRUE, NOISE, NOISE)


@pytest.fixture(scope="module")
def recovered(cartpole: SimpleModel, clean: list[Trajectory]) -> SysIdResult:
    return identify(cartpole, clean, CFG, cartpole.nominal_parameters)


def test_recovers_cartpole_parameters_within_5_percent(cartpole: SimpleModel, recovered: SysIdResult) -> None:
    assert np.all(np.abs(cartpole.nominal_parameters - RHO_TRUE) / RHO_TRUE > 0.25)  # a real change to find
    np.testing.assert_allclose(recovered.rho, RHO_TRUE, rtol=0.05)
    assert recovered.success and recovered.reason == ""
    assert recovered.windows_used == 8 * 3 and recovered.windows_dropped == 0
    assert recovered.nll_after < recovered.nll_before
    assert recovered.p_value < 1e-9  # a real change is far past the likelihood-ratio test
    lo, hi = cartpole.parameter_bounds
    assert np.all(recovered.rho >= lo) and np.all(recovered.rho <= hi)


def test_reported_nll_matches_an_independent_rollout(
    cartpole: SimpleModel, clean: list[Trajectory], recovered: SysIdResult
) -> None:
    """nll_after is the Gaussian NLL of the observations along torch rollouts from the returned states."""
    dyn = SymbolicDynamics.from_model(cartpole)
    windows = split_windows(clean, CFG.window)
    u = torch.tensor(np.stack([w.u for w in windows]))
    z = dyn.rollout(torch.tensor(recovered.initial_states), u, torch.tensor(recovered.rho))
    y_hat = z[..., : cartpole.observation_dim].numpy()
    mu = np.stack([w.mu_y for w in windows])
    sigma = np.stack([w.sigma_y for w in windows])
    total = float(np.sum(0.5 * ((y_hat - mu) / sigma) ** 2 + np.log(sigma) + 0.5 * math.log(2 * math.pi)))
    assert recovered.nll_after == pytest.approx(total, rel=1e-9)
    # At the optimum each normalised residual is about one noise draw: NLL ≈ N·(½ + log σ + ½ log 2π).
    observations = sum(w.mu_y.size for w in windows)
    expected = observations * (0.5 + math.log(NOISE) + 0.5 * math.log(2 * math.pi))
    assert recovered.nll_after == pytest.approx(expected, abs=0.1 * observations)


@settings(max_examples=40, deadline=None)
@given(statistic=st.floats(0.0, 80.0), dof=st.integers(1, 8))
def test_likelihood_ratio_p_value_is_the_chi2_survival_function(statistic: float, dof: int) -> None:
    assert likelihood_ratio_p_value(statistic, dof) == pytest.approx(scipy.stats.chi2.sf(statistic, dof), rel=1e-9, abs=1e-15)


def test_an_insignificant_fit_keeps_rho_init_unless_significance_is_off(cartpole: SimpleModel) -> None:
    """Two windows of data from the nominal ρ itself: the maximum-likelihood ρ wanders (noise), the test keeps ρ."""
    rho_init = cartpole.nominal_parameters
    data = synthetic(cartpole, np.random.default_rng(3), 1, 39, rho_init, NOISE, NOISE)
    kept = identify(cartpole, data, CFG, rho_init)
    np.testing.assert_array_equal(kept.rho, rho_init)
    assert kept.p_value >= CFG.significance and "no significant improvement" in kept.reason
    assert kept.nll_after == kept.nll_before and kept.windows_used == 2
    assert np.abs(kept.fitted_rho - rho_init).max() > 1e-3  # there was a different maximum to refuse
    plain = identify(cartpole, data, CFG.model_copy(update={"significance": None}), rho_init)
    np.testing.assert_allclose(plain.rho, kept.fitted_rho, rtol=1e-9)
    assert plain.nll_after < plain.nll_before


def test_drops_windows_that_look_uncertain(cartpole: SimpleModel, clean: list[Trajectory], recovered: SysIdResult) -> None:
    """Episodes of a very different system with large σʸ are dropped: the estimate is exactly the clean one."""
    rng = np.random.default_rng(1)
    corrupted = synthetic(cartpole, rng, 4, 58, np.array([0.3, 2.0, 1.5]), noise=0.2, sigma=0.2)
    mixed = [corrupted[0], *clean[:4], corrupted[1], *clean[4:], *corrupted[2:]]
    result = identify(cartpole, mixed, CFG, cartpole.nominal_parameters)
    assert result.windows_dropped == 4 * 3
    assert result.windows_used == recovered.windows_used
    np.testing.assert_allclose(result.rho, recovered.rho, rtol=1e-9)
    np.testing.assert_allclose(result.rho, RHO_TRUE, rtol=0.05)


def test_uncertain_everywhere_keeps_rho_init(cartpole: SimpleModel) -> None:
    data = synthetic(cartpole, np.random.default_rng(2), 2, 30, RHO_TRUE, noise=0.2, sigma=0.2)
    rho_init = cartpole.nominal_parameters
    result = identify(cartpole, data, CFG, rho_init)
    np.testing.assert_array_equal(result.rho, rho_init)
    assert result.windows_used == 0 and result.windows_dropped == 2 and "σ" in result.reason


def test_model_without_parameters_returns_rho_init() -> None:
    def dynamics(z: ca.SX, u: ca.SX, rho: ca.SX) -> ca.SX:
        return z + 0.1 * u

    model = SimpleModel(
        name="toy_integrator",
        state_names=("x",),
        observation_dim=1,
        control_names=("v",),
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=(),
        dt=0.1,
        dynamics=dynamics,
        sample_states=lambda rng, count: rng.uniform(-1, 1, (count, 1)),
        sample_rollout_inputs=lambda rng, count, steps: (rng.uniform(-1, 1, (count, 1)), rng.uniform(-1, 1, (count, steps, 1))),
    )
    traj = Trajectory(np.zeros((30, 1)), np.full((30, 1), 1e-4), np.zeros((30, 1)))
    result = identify(model, [traj], SysIdConfig(window=10), np.zeros(0))
    assert result.rho.shape == (0,) and "no parameters" in result.reason


def test_rho_init_outside_the_box_is_clipped_and_bad_shape_rejected(cartpole: SimpleModel, clean: list[Trajectory]) -> None:
    with pytest.raises(ValueError, match="3 entries"):
        identify(cartpole, clean, CFG, np.ones(2))
    lo, hi = cartpole.parameter_bounds
    short = SysIdConfig(window=5, max_windows=6, max_iterations=50)
    result = identify(cartpole, clean[:2], short, hi * 10)
    assert np.all(result.rho >= lo) and np.all(result.rho <= hi)
    assert result.windows_used == 6 and result.windows_old == 2 * 14 - 6


# --------------------------------------------------------------------------------------------- windowing


@st.composite
def trajectories(draw: st.DrawFn) -> list[Trajectory]:
    lengths = draw(st.lists(st.integers(1, 40), min_size=1, max_size=4))
    out = []
    for i, t in enumerate(lengths):
        mu = np.arange(t, dtype=float)[:, None] + 1000.0 * i  # row id, unique across trajectories
        sigma = np.array(draw(st.lists(st.floats(0.001, 0.2), min_size=t, max_size=t)))[:, None]
        out.append(Trajectory(mu, sigma**2, -mu))
    return out


@settings(max_examples=60, deadline=None)
@given(trajs=trajectories(), length=st.integers(2, 12))
def test_windows_cover_every_transition_once(trajs: list[Trajectory], length: int) -> None:
    windows = split_windows(trajs, length)
    covered: list[tuple[float, float]] = []
    for w in windows:
        assert w.mu_y.shape == (length, 1) and w.u.shape == (length - 1, 1)
        traj = trajs[w.trajectory]
        np.testing.assert_array_equal(w.mu_y, traj.mu_y[w.start : w.start + length])
        np.testing.assert_array_equal(w.u, traj.u[w.start : w.start + length - 1])
        np.testing.assert_allclose(w.sigma_y, traj.sigma_y[w.start : w.start + length])
        covered += [(float(w.mu_y[t, 0]), float(w.mu_y[t + 1, 0])) for t in range(length - 1)]
    assert len(covered) == len(set(covered))  # no transition twice
    for i, traj in enumerate(trajs):
        full = (len(traj) - 1) // (length - 1) * (length - 1)  # transitions before the short tail
        expected = {(1000.0 * i + t, 1000.0 * i + t + 1) for t in range(full)} if len(traj) >= length else set()
        assert {c for c in covered if c[0] // 1000 == i} == expected
    assert [(w.trajectory, w.start) for w in windows] == sorted((w.trajectory, w.start) for w in windows)


@settings(max_examples=60, deadline=None)
@given(trajs=trajectories(), length=st.integers(2, 12), threshold=st.floats(0.01, 0.2), max_windows=st.integers(1, 20))
def test_selection_keeps_the_most_recent_certain_windows(
    trajs: list[Trajectory], length: int, threshold: float, max_windows: int
) -> None:
    windows = split_windows(trajs, length)
    kept, dropped, old = select_windows(windows, threshold, max_windows)
    certain = [w for w in windows if float(np.mean(w.sigma_y)) <= threshold]
    assert dropped == len(windows) - len(certain)
    assert len(kept) == min(len(certain), max_windows) and old == len(certain) - len(kept)
    assert [id(w) for w in kept] == [id(w) for w in certain[len(certain) - len(kept) :]]
