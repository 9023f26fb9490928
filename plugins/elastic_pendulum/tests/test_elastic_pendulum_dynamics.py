"""The elastic-pendulum dynamics against references that do not share its code.

References: scipy's Radau IIA on the same ODE written independently in Cartesian coordinates
(``elastic_reference.py``), energy and horizontal momentum without damping or force, projectile motion while
the tether is slack, and the cart-pole's swing in the limit of a stiff tether. Numbers measured with
``SUBSTEPS = 6``; each bound is about 2-3x the measurement.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
from elastic_reference import FORCE_SCALE, GRAVITY, energy, radau, swinging_state
from lvspc_cartpole import CARTPOLE_MODEL
from lvspc_core.symbolic import SymbolicDynamics

from lvspc_elastic_pendulum.dynamics import DT, REST_LENGTH
from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL

DYN = SymbolicDynamics.from_model(ELASTIC_PENDULUM_MODEL)
NOMINAL = np.array([p.nominal for p in ELASTIC_PENDULUM_MODEL.parameters])
#: The box's stiff corners: a light end on a light cart (the fastest stretch mode, ω ≈ 1.5e3 rad/s) and a
#: heavy end on a light cart (mass ratio 5).
STIFF_LIGHT = np.array([0.3, 0.05, 1e5, 1.0])
STIFF_HEAVY = np.array([0.3, 1.5, 1e5, 1.0])


def simulate(z0: np.ndarray, rho: np.ndarray, steps: int, u: float = 0.0) -> np.ndarray:
    """States ``[steps + 1, 6]`` from ``z0`` under a constant command ``u``."""
    controls = torch.full((steps, 1), u, dtype=torch.float64)
    with torch.no_grad():
        return DYN.rollout(torch.as_tensor(z0), controls, torch.as_tensor(rho)).numpy()


def distance(z: np.ndarray) -> np.ndarray:
    return np.hypot(z[..., 1] - z[..., 0], z[..., 2])


@pytest.mark.parametrize(
    ("rho", "u", "bound"),
    [
        (NOMINAL, 0.05, 2e-3),  # measured 0.87 mm
        (STIFF_LIGHT, 0.05, 1e-2),  # 3.4 mm
        (STIFF_HEAVY, 0.05, 1e-2),  # 3.7 mm
        # 6 N on the cart pulls the tether slack: 7.1 mm at nominal, 7.6 cm at the stiff corner (a tether that
        # cannot let go, a rigid pole, was 6 cm and 97 cm off)
        (NOMINAL, 0.3, 2e-2),
        (STIFF_LIGHT, 0.3, 0.15),
    ],
    ids=["nominal", "stiff-light", "stiff-heavy", "nominal-pulled-slack", "stiff-light-pulled-slack"],
)
def test_one_second_matches_radau_on_the_same_ode(rho: np.ndarray, u: float, bound: float) -> None:
    z0 = swinging_state(1.2, rho, omega=1.0)
    ours = simulate(z0, rho, 20, u)
    reference = radau(z0, rho, np.arange(21) * DT, u)
    assert np.abs(ours[:, :3] - reference[:, :3]).max() < bound


@pytest.mark.parametrize(
    ("rho", "bound", "momentum_bound"),
    # measured over 10 s: energy 4.3e-3 and 2.7e-3 of the swing's, momentum 7.9e-4 and 8.5e-3 of the mass's
    [(NOMINAL, 1e-2, 2e-3), (STIFF_LIGHT, 1e-2, 2e-2)],
    ids=["nominal", "stiff-light"],
)
def test_energy_and_momentum_are_kept_without_damping_or_force(rho: np.ndarray, bound: float, momentum_bound: float) -> None:
    """Horizontal momentum is linear in Cartesian velocities but not in the polar ones integrated, so it is
    kept to the integrator's accuracy, not exactly (relative to the mass's largest momentum)."""
    rho = rho.copy()
    rho[3] = 0.0  # ζ = 0, below the box: the dynamics take it, and nothing then dissipates
    z = simulate(swinging_state(1.2, rho), rho, 200)
    e = energy(z, rho)
    swing = e[0] - energy(swinging_state(0.0, rho), rho)
    assert np.abs(e - e[0]).max() < bound * swing
    momentum = rho[0] * z[:, 3] + rho[1] * z[:, 4]  # the tether's pull is internal to cart + mass
    swing_momentum = rho[1] * np.hypot(z[:, 4], z[:, 5]).max()
    assert np.abs(momentum - momentum[0]).max() < momentum_bound * swing_momentum


def projectile(z0: np.ndarray, rho: np.ndarray, u: float, t: float) -> np.ndarray:
    acc = np.array([FORCE_SCALE * u / rho[0], 0.0, -GRAVITY])
    return np.concatenate([z0[:3] + z0[3:] * t + 0.5 * acc * t * t, z0[3:] + acc * t])


def test_a_slack_mass_falls_freely() -> None:
    """Well inside the rest length the tether does nothing: cart and mass follow their parabolas exactly."""
    rng = np.random.default_rng(0)
    for _ in range(20):
        theta, d = rng.uniform(-np.pi, np.pi), rng.uniform(0.0, 0.6)
        z0 = np.array([rng.uniform(-1, 1), 0.0, 0.0, *rng.uniform(-1, 1, 3)])
        z0[1], z0[2] = z0[0] + d * np.sin(theta), -d * np.cos(theta)
        u = rng.uniform(-1, 1)
        z = simulate(z0, NOMINAL, 4, u)
        slack = distance(z) < 0.8 * REST_LENGTH
        steps = int(np.argmin(slack)) if not slack.all() else len(z)
        for t in range(steps):
            np.testing.assert_allclose(z[t], projectile(z0, NOMINAL, u, t * DT), atol=1e-12)


def test_a_slack_mass_near_the_rest_length_falls_nearly_freely() -> None:
    """Within 0.2 m of taut the step blends in the polar integrator: 0.57 mm off the parabola after one step
    from 0.95 m (measured), still slack."""
    z0 = np.array([0.0, 0.95 * np.sin(0.5), -0.95 * np.cos(0.5), 0.5, 1.0, 1.5])
    z1 = simulate(z0, NOMINAL, 1, 0.4)[1]
    assert distance(z1) < REST_LENGTH
    assert np.abs(z1 - projectile(z0, NOMINAL, 0.4, DT)).max() < 2e-3


def test_a_stiff_tether_swings_like_the_cart_pole() -> None:
    """k → ∞ is the cart-pole with a 1 m pole: over 1 s of swing from 1.2 rad the two part by 2 cm at
    k = 1e3, 3.0 mm at 1e4 and 1.7 mm at 1e5 (measured; what is left at 1e5 is the two integrators' error)."""
    cartpole = SymbolicDynamics.from_model(CARTPOLE_MODEL)
    gaps = []
    for stiffness in (1e3, 1e4, 1e5):
        rho = np.array([1.0, 0.5, stiffness, 1.0])
        z0 = swinging_state(1.2, rho)
        ours = simulate(z0, rho, 20)
        with torch.no_grad():
            pole = cartpole.rollout(
                torch.as_tensor([z0[0], z0[1], z0[2], 0.0, 0.0]),
                torch.zeros(20, 1, dtype=torch.float64),
                torch.as_tensor([1.0, 0.5, 0.0]),
            ).numpy()
        gaps.append(np.abs(ours[:, :3] - pole[:, :3]).max())
    assert gaps[0] > gaps[1] > gaps[2]
    assert gaps[0] < 0.05 and gaps[2] < 4e-3


def test_random_states_of_the_scene_stay_finite_at_every_corner_of_the_box() -> None:
    """What a filter's sigma points visit: the mass anywhere within 1.1 m of the pivot, velocities of 3 m/s
    (standard deviation); measured: none of 2,000 diverges in 10 steps at any corner."""
    rng = np.random.default_rng(1)
    count = 2000
    theta, d, x = rng.uniform(-np.pi, np.pi, count), rng.uniform(0.0, 1.1, count), rng.uniform(-1.2, 1.2, count)
    z = torch.as_tensor(np.stack([x, x + d * np.sin(theta), -d * np.cos(theta), *rng.normal(0, 3, (3, count))], -1))
    u = torch.as_tensor(rng.uniform(-1, 1, (count, 1)))
    corners = itertools.product(*((p.lower, p.upper) for p in ELASTIC_PENDULUM_MODEL.parameters))
    with torch.no_grad():
        for rho in corners:
            state = z
            for _ in range(10):
                state = DYN(state, u, torch.as_tensor(rho, dtype=torch.float64))
            assert torch.isfinite(state).all() and state.abs().max() < 1e3, rho
