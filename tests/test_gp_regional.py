"""Does the transition GP see a *regional* model error where it is, in the σ that MPPI reads?

The true system is a double integrator z = (p, v) observed in p only (as the cart-pole is observed in its
positions), with an extra acceleration ACCELERATION only while p is inside BAND: a deterministic force the
simple model (the plain double integrator) does not know, the gust of ``cartpole_gusty`` in one dimension.
A zero-mean GP can only show it as variance. One step inside the band, the force moves p by ½·a·dt² = 2.5 cm
and v by a·dt = 1 m/s.

MPPI takes σᶻ as ``sqrt(transition.variance(z, u, outputs))`` on the entries its cost declares; the tether
task costs declare the *positions*. Measured (these settings, seed 0): with the default ``marginal``
objective the GP puts the force into the velocity's Q (σ_v 0.66 m/s in the band, 0.15 outside) and leaves σ_p
at its floor (0.005 m in the band, 0.006 outside): it explains the position error of the step after as
velocity noise, and MPPI's σ is one-step, so nothing carries σ_v into the positions. With ``elbo`` neither is
localised (σ_v 0.71 inside, 0.72 outside; σ_p 0.042 and 0.041): the ELBO leaves Q on unobserved states free
(lvspc_core/learning/gp.py). The position checks, and the ELBO's velocity check, are therefore expected
failures: a cost that reads σ_pos only is blind to a force error. About a minute on a loaded 2-core machine.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.trajectory import Trajectory

F64 = torch.float64
DT = 0.05
BAND = (0.2, 0.6)
ACCELERATION = 20.0
NOISE = 0.005
POSITION, VELOCITY = 0, 1

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _simple(z: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """The simple model: the exact zero-order-hold double integrator, no band."""
    p, v, a = z[..., 0], z[..., 1], u[..., 0]
    return torch.stack([p + DT * v + 0.5 * DT**2 * a, v + DT * a], dim=-1)


def _trajectories(seed: int, count: int = 12, steps: int = 40) -> list[Trajectory]:
    """PD-steered visits to random set points in [-1, 1] (about a fifth of the steps in the band)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        p, v, goal = rng.uniform(-1, 1), 0.0, 0.0
        mus, us = [], []
        for t in range(steps):
            if t % 10 == 0:
                goal = rng.uniform(-1, 1)
            u = float(np.clip(8.0 * (goal - p) - 4.0 * v + rng.normal(0.0, 2.0), -10.0, 10.0))
            mus.append([p + rng.normal(0.0, NOISE)])
            us.append([u])
            a = u + (ACCELERATION if BAND[0] <= p <= BAND[1] else 0.0)
            p, v = p + DT * v + 0.5 * DT**2 * a, v + DT * a
        out.append(Trajectory(np.array(mus), np.full((steps, 1), NOISE**2), np.array(us)))
    return out


def _points(low: float, high: float, seed: int, count: int = 1000) -> tuple[torch.Tensor, torch.Tensor]:
    """States with p uniform in [low, high], the data's speeds and controls."""
    gen = torch.Generator().manual_seed(seed)
    p = low + (high - low) * torch.rand(count, 1, generator=gen, dtype=F64)
    v = 2.0 * torch.rand(count, 1, generator=gen, dtype=F64) - 1.0
    u = 10.0 * (2.0 * torch.rand(count, 1, generator=gen, dtype=F64) - 1.0)
    return torch.cat([p, v], dim=1), u


def _fit(objective: str, iterations: int) -> TransitionGP:
    """The full variant's GP (zero mean), created and fitted as the runner's learn step does."""
    cfg = GPConfig(
        inducing_points=32, iterations=iterations, window=20, batch_windows=16, observation_samples=1, objective=objective
    )
    gp = TransitionGP.create(2, 1, cfg, free_mean=False, device="cpu", dtype=F64)
    gp.fit(_trajectories(0), _simple, FilterConfig(), 1.0, generator=torch.Generator().manual_seed(0))
    return gp


@pytest.fixture(scope="module")
def marginal() -> TransitionGP:
    return _fit("marginal", 150)


@pytest.fixture(scope="module")
def elbo() -> TransitionGP:
    return _fit("elbo", 60)


def _sigma(gp: TransitionGP, entry: int, low: float, high: float, seed: int) -> float:
    """Median σ of one state entry over states with p in [low, high], read as MPPI reads it."""
    z, u = _points(low, high, seed)
    return float(gp.variance(z, u, outputs=[entry]).clamp_min(0.0).sqrt().median())


def _inside_outside(gp: TransitionGP, entry: int) -> tuple[float, float]:
    """σ in the middle of the band, and the larger of σ left and right of it (0.4 and 0.2 m clear of its edges,
    for the kernel's reach)."""
    inside = _sigma(gp, entry, 0.25, 0.55, 1)
    return inside, max(_sigma(gp, entry, -0.9, -0.2, 2), _sigma(gp, entry, 0.8, 0.95, 3))


def test_marginal_velocity_sigma_is_higher_inside_the_band(marginal: TransitionGP) -> None:
    inside, outside = _inside_outside(marginal, VELOCITY)
    assert inside > 3.0 * outside, (inside, outside)
    assert 0.2 < inside < 3.0  # of the order of the force's 1 m/s per step, not a runaway


@pytest.mark.xfail(strict=True, reason="the ELBO leaves Q on the unobserved velocity free: large everywhere")
def test_elbo_velocity_sigma_is_higher_inside_the_band(elbo: TransitionGP) -> None:
    inside, outside = _inside_outside(elbo, VELOCITY)
    assert inside > 3.0 * outside, (inside, outside)


@pytest.mark.xfail(strict=True, reason="the GP explains a force error as velocity noise; σ_pos stays at its floor")
@pytest.mark.parametrize("objective", ["marginal", "elbo"])
def test_position_sigma_is_higher_inside_the_band(objective: str, request: pytest.FixtureRequest) -> None:
    inside, outside = _inside_outside(request.getfixturevalue(objective), POSITION)
    assert inside > 2.0 * outside, (inside, outside)


@pytest.mark.parametrize("objective", ["marginal", "elbo"])
def test_the_zero_mean_gp_keeps_its_mean_at_zero(objective: str, request: pytest.FixtureRequest) -> None:
    gp = request.getfixturevalue(objective)
    z, u = _points(-1.0, 1.0, 4)
    assert torch.count_nonzero(gp.mean_correction(z, u)) == 0
    assert torch.count_nonzero(gp.gpytorch_mean(z, u)) == 0
