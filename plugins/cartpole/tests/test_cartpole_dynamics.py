"""The cart-pole dynamics against physics that does not depend on how they are written.

References: conservation of energy (no force, no damping), conservation / impulse of horizontal momentum
(the damping torque is internal to cart + pole), the analytic small-angle frequency of a cart-pole, the pole
length carried by the state, and central finite differences of the CasADi function for its Jacobian.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.symbolic import SymbolicDynamics

from lvspc_cartpole.dynamics import DT, FORCE_SCALE, GRAVITY, MIN_LENGTH
from lvspc_cartpole.model import CARTPOLE_MODEL
from lvspc_cartpole.sampling import states_from_angles

DYN = SymbolicDynamics.from_model(CARTPOLE_MODEL)


def t64(x: np.ndarray) -> torch.Tensor:
    return torch.as_tensor(np.asarray(x, dtype=np.float64))


def simulate(z0: np.ndarray, rho: np.ndarray, steps: int, u: float | np.ndarray = 0.0) -> np.ndarray:
    """States ``[steps + 1, B, 5]`` under a constant command ``u``."""
    z = t64(np.atleast_2d(z0))
    controls = torch.full((z.shape[0], steps, 1), 0.0, dtype=torch.float64) + t64(np.asarray(u)).reshape(-1, 1, 1)
    with torch.no_grad():
        return DYN.rollout(z, controls, t64(rho)).numpy().transpose(1, 0, 2)


def energy(z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """Kinetic + potential energy from the positions and velocities in z (mass velocity = v + θ̇ × offset)."""
    m_cart, m_pole = rho[0], rho[1]
    dx, dy = z[..., 1] - z[..., 0], z[..., 2]
    v, w = z[..., 3], z[..., 4]
    vx_mass, vy_mass = v - w * dy, w * dx
    return 0.5 * m_cart * v**2 + 0.5 * m_pole * (vx_mass**2 + vy_mass**2) + m_pole * GRAVITY * z[..., 2]


def momentum(z: np.ndarray, rho: np.ndarray) -> np.ndarray:
    dy = z[..., 2]
    return rho[0] * z[..., 3] + rho[1] * (z[..., 3] - z[..., 4] * dy)


def lengths(z: np.ndarray) -> np.ndarray:
    return np.hypot(z[..., 1] - z[..., 0], z[..., 2])


RNG = np.random.default_rng(0)
STATES = CARTPOLE_MODEL.sample_states(RNG, 32)


@pytest.mark.parametrize(
    ("rho", "tolerance"),
    [
        ([1.0, 0.5, 0.0], 1e-5),  # nominal
        ([5.0, 0.05, 0.0], 1e-5),  # heavy cart, light mass
        ([0.3, 1.5, 0.0], 1e-2),  # the stiffest corner of the parameter box (mass/cart = 5)
    ],
)
def test_energy_is_conserved_without_force_and_damping(rho: list[float], tolerance: float) -> None:
    rho_a = np.array(rho)
    traj = simulate(STATES, rho_a, steps=200)  # 10 s
    e = energy(traj, rho_a)
    scale = np.abs(e[0]) + rho_a[1] * GRAVITY * lengths(traj[0])  # energy relative to the pendulum's depth
    drift = np.abs(e - e[0]) / scale
    assert drift.max() < tolerance, f"energy drifted by {drift.max():.3g} of its scale over 10 s"


def test_damping_dissipates_energy_monotonically() -> None:
    rho = np.array([1.0, 0.5, 0.3])
    e = energy(simulate(STATES, rho, steps=100), rho)
    assert np.all(np.diff(e, axis=0) < 1e-9), "energy increased under pure damping"
    assert np.all(e[-1] < e[0] - 1e-3), "damping removed no energy"


@pytest.mark.parametrize("u", [0.0, 0.7, -1.0])
def test_horizontal_momentum_changes_by_the_impulse(u: float) -> None:
    """d/dt (m_c ẋ_cart + m_p ẋ_mass) = F: the pivot torque (damping) is internal and gravity is vertical."""
    rho = np.array([0.8, 1.2, 0.4])
    traj = simulate(STATES, rho, steps=40, u=u)
    p = momentum(traj, rho)
    expected = p[0] + FORCE_SCALE * u * DT * np.arange(41)[:, None]
    np.testing.assert_allclose(p, expected, rtol=0, atol=2e-6 * (1 + np.abs(p).max()))


def crossing_period(signal: np.ndarray, dt: float) -> float:
    """Mean period from upward zero crossings, linearly interpolated."""
    i = np.nonzero((signal[:-1] < 0) & (signal[1:] >= 0))[0]
    times = (i + signal[i] / (signal[i] - signal[i + 1])) * dt
    return float(np.mean(np.diff(times)))


@pytest.mark.parametrize("length", [0.7, 1.0, 1.3])
def test_small_angle_period_of_a_pendulum_on_a_heavy_cart(length: float) -> None:
    z0 = states_from_angles(np.array(0.2), np.array(0.01), np.array(length), np.array(0.0), np.array(0.0))
    traj = simulate(z0, np.array([1e6, 0.5, 0.0]), steps=400)[:, 0]
    period = crossing_period(traj[:, 1] - traj[:, 0], DT)
    expected = 2 * math.pi * math.sqrt(length / GRAVITY)
    assert period == pytest.approx(expected, rel=1e-4)


def test_small_angle_frequency_on_a_free_light_cart() -> None:
    """Linearised cart-pole without force: ω² = g (m_c + m_p) / (m_c L)."""
    m_cart, m_pole, length = 0.4, 1.0, 1.0
    z0 = states_from_angles(np.array(0.0), np.array(0.01), np.array(length), np.array(0.0), np.array(0.0))
    traj = simulate(z0, np.array([m_cart, m_pole, 0.0]), steps=400)[:, 0]
    period = crossing_period(traj[:, 1] - traj[:, 0], DT)
    omega = math.sqrt(GRAVITY * (m_cart + m_pole) / (m_cart * length))
    assert period == pytest.approx(2 * math.pi / omega, rel=1e-3)


def test_pole_length_is_carried_exactly() -> None:
    rng = np.random.default_rng(1)
    lo, hi = CARTPOLE_MODEL.parameter_bounds
    rho = rng.uniform(lo, hi)
    z = t64(STATES)
    start = lengths(STATES)
    with torch.no_grad():
        for _ in range(100):
            z = DYN(z, t64(rng.uniform(-1, 1, (len(STATES), 1))), t64(rho))
    np.testing.assert_allclose(lengths(z.numpy()), start, rtol=1e-12)


def test_hanging_at_rest_is_an_equilibrium_and_force_accelerates_the_cart() -> None:
    z0 = np.array([0.3, 0.3, -1.0, 0.0, 0.0])
    rho = CARTPOLE_MODEL.nominal_parameters
    np.testing.assert_allclose(simulate(z0, rho, 20)[-1, 0], z0, atol=1e-12)
    pushed = simulate(z0, rho, 1, u=1.0)[-1, 0]
    # Over one short step the pendulum barely reacts: the cart starts as a free body of mass m_c.
    assert pushed[3] == pytest.approx(FORCE_SCALE / rho[0] * DT, rel=0.1)
    assert pushed[4] < 0, "pushing the cart right must swing the hanging mass back (θ̇ < 0)"


def test_jacobian_matches_central_differences() -> None:
    rng = np.random.default_rng(2)
    f = DYN.function
    for z in STATES[:4]:
        u = rng.uniform(-1, 1, 1)
        rho = rng.uniform(*CARTPOLE_MODEL.parameter_bounds)
        jac = [np.asarray(j) for j in DYN.jacobian_function(z, u, rho)]
        for which, (x, analytic) in enumerate(zip((z, u, rho), jac)):
            numeric = np.zeros_like(analytic)
            for j in range(len(x)):
                step = 1e-6 * max(1.0, abs(x[j]))
                args_p = [np.array(a, dtype=float) for a in (z, u, rho)]
                args_m = [np.array(a, dtype=float) for a in (z, u, rho)]
                args_p[which][j] += step
                args_m[which][j] -= step
                numeric[:, j] = (np.asarray(f(*args_p)) - np.asarray(f(*args_m))).ravel() / (2 * step)
            np.testing.assert_allclose(analytic, numeric, rtol=1e-5, atol=1e-6)


finite = st.floats(allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(
    x_cart=st.floats(-3, 3),
    offset=st.tuples(st.floats(-2, 2), st.floats(-2, 2)),
    velocities=st.tuples(st.floats(-20, 20), st.floats(-30, 30)),
    u=st.floats(-1, 1),
    rho_unit=st.tuples(st.floats(0, 1), st.floats(0, 1), st.floats(0, 1)),
)
def test_dynamics_and_jacobian_are_finite_everywhere(
    x_cart: float,
    offset: tuple[float, float],
    velocities: tuple[float, float],
    u: float,
    rho_unit: tuple[float, float, float],
) -> None:
    """Including the mass on (or next to) the cart, where the smooth length floor keeps 1/L bounded."""
    lo, hi = CARTPOLE_MODEL.parameter_bounds
    rho = lo + np.array(rho_unit) * (hi - lo)
    z = np.array([x_cart, x_cart + offset[0], offset[1], *velocities])
    out = np.asarray(DYN.function(z, [u], rho)).ravel()
    assert np.all(np.isfinite(out))
    assert all(np.all(np.isfinite(np.asarray(j))) for j in DYN.jacobian_function(z, [u], rho))
    assert lengths(out) == pytest.approx(lengths(z), rel=1e-9, abs=1e-12)


def test_mass_on_the_cart_stays_there_with_bounded_motion() -> None:
    z = np.array([0.1, 0.1, 0.0, 0.5, 2.0])
    out = np.asarray(DYN.function(z, [1.0], CARTPOLE_MODEL.nominal_parameters)).ravel()
    assert out[1] == pytest.approx(out[0]) and out[2] == pytest.approx(0.0)
    assert np.all(np.abs(out[3:]) < 1.0 / MIN_LENGTH**2)


def test_stiff_damping_on_a_short_light_pole_decays_stably_and_conserves_momentum() -> None:
    """b / (m_p L²) = 2 / (0.05 · 0.2²) = 1000 1/s: explicit RK4 at h = 12.5 ms would explode."""
    rho = np.array([0.3, 0.05, 2.0])
    z0 = states_from_angles(np.array(0.0), np.array(0.5), np.array(0.2), np.array(0.3), np.array(8.0))
    traj = simulate(z0, rho, steps=10)[:, 0]
    assert np.all(np.isfinite(traj))
    assert abs(traj[1, 4]) < 0.5, "θ̇ should be damped out within one control period"
    p = momentum(traj, rho)
    np.testing.assert_allclose(p, p[0], rtol=0, atol=2e-5)  # RK4 keeps the non-linear momentum to ~1e-6
