"""The method's defining property: the zero-mean GP's σᶻ is higher where the simple model is wrong.

The true system is a double integrator z = (p, v) observed in p only (as the cart-pole is observed in its
positions), with an extra acceleration ACCELERATION only while p is inside BAND: a deterministic force the
simple model (the plain double integrator) does not know, the gust of ``cartpole_gusty`` in one dimension.
A zero-mean GP can only show it as variance. One step inside the band, the force moves p by ½·a·dt² = 2.5 cm
and v by a·dt = 1 m/s.

MPPI takes σᶻ as ``sqrt(transition.variance(z, u, outputs))`` on the entries its cost declares
(``sigma_entries``), and the cost prices ``‖σᶻ‖`` over them. The ``cartpole_gusty`` cost declares every entry
(positions and velocities); the tether cost declares the positions, the observed entries. On this toy that is
(p, v) and p alone (PRICED).

Measured with the default ``marginal`` objective (these settings, data and fit seeds 0–7; 1000 states inside
the band and 1000 outside): ‖σᶻ‖ over every entry has a median 4.95–8.26× higher inside than outside, AUC
0.998–1.000 (seed 0: 0.66 against 0.13 m/s), all of it in the velocity; σ on the position is *not* higher
(median ratio 0.65–0.89, AUC 0.36–0.46; seed 0: 0.0046 against 0.0055 m). The GP explains the position error of
the step after as velocity noise, and MPPI's σ is one-step, so nothing carries σ_v into the positions: a cost
that prices the positions only is blind to a force error. The same fit with the mean left free (the
``gp-mean`` variant, which is what removing the zero-mean constraint gives) learns the force as μ_f and keeps
less of it in σ: ratio 2.0–2.6, AUC 0.83–0.97 over seeds 0–2, below both thresholds here.

With ``elbo`` neither entry is localised (σ_v 0.71 inside, 0.72 outside; σ_p 0.042 and 0.041): the ELBO over
the filtering distribution leaves Q on unobserved states free (lvspc_core/learning/gp.py). It is not the
objective the runs use; its check is an expected failure.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.diagnostics.events import auc
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.trajectory import Trajectory

F64 = torch.float64
DT = 0.05
BAND = (0.2, 0.6)
ACCELERATION = 20.0
NOISE = 0.005
POSITION, VELOCITY = 0, 1
#: The toy's entries each cost prices: ``cartpole_gusty`` every entry, the tether task the positions.
PRICED = {"cartpole_gusty": (POSITION, VELOCITY), "tether": (POSITION,)}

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


def _priced_sigma(gp: TransitionGP, entries: tuple[int, ...], low: float, high: float, seed: int) -> np.ndarray:
    """‖σᶻ‖ over ``entries`` at states with p in [low, high], read as MPPI reads it and the cost prices it."""
    z, u = _points(low, high, seed)
    sigma = gp.variance(z, u, outputs=list(entries)).clamp_min(0.0).sqrt()
    return torch.linalg.vector_norm(sigma, dim=-1).numpy()


def _inside_outside(gp: TransitionGP, entries: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Priced σ in the middle of the band, and left and right of it (0.4 and 0.2 m clear of its edges, for the
    kernel's reach)."""
    inside = _priced_sigma(gp, entries, 0.25, 0.55, 1)
    outside = np.concatenate([_priced_sigma(gp, entries, -0.9, -0.2, 2), _priced_sigma(gp, entries, 0.8, 0.95, 3)])
    return inside, outside


def _ratio(inside: np.ndarray, outside: np.ndarray) -> float:
    return float(np.median(inside) / np.median(outside))


def test_the_zero_mean_gp_marks_the_band_in_the_sigma_the_gusty_cost_prices(marginal: TransitionGP) -> None:
    """The property itself, with the runs' objective: σᶻ up where the model is wrong, the mean exactly zero.

    Thresholds sit below the zero-mean GP's worst measured seed (ratio 4.95, AUC 0.998) and above the free-mean
    GP's best (2.64, 0.969): the test fails when the GP may bend its predictions instead.
    """
    inside, outside = _inside_outside(marginal, PRICED["cartpole_gusty"])
    assert _ratio(inside, outside) >= 4.0, (np.median(inside), np.median(outside))
    assert auc(inside, outside) >= 0.99
    assert 0.2 < np.median(inside) < 3.0  # of the order of the force's 1 m/s per step, not a runaway
    z, u = _points(-1.0, 1.0, 4)
    assert torch.count_nonzero(marginal.mean_correction(z, u)) == 0
    assert torch.count_nonzero(marginal.gpytorch_mean(z, u)) == 0


def test_the_marginal_gp_puts_the_force_in_the_velocity_not_in_the_position(marginal: TransitionGP) -> None:
    """What the tether cost (positions only) sees of a force error: nothing. σ_p is not higher in the band
    (measured median ratio 0.65–0.89, AUC 0.36–0.46 over seeds 0–7) while σ_v is: a force enters the position
    through the velocity one step later, and one-step σᶻ does not carry it there. A GP or a σ propagation that
    made σ_p rise in the band fails this test, and then the tether cost's choice of entries should be revisited.
    """
    p_in, p_out = _inside_outside(marginal, PRICED["tether"])
    assert _ratio(p_in, p_out) < 1.1, (np.median(p_in), np.median(p_out))
    assert auc(p_in, p_out) < 0.55
    v_in, v_out = _inside_outside(marginal, (VELOCITY,))
    assert auc(v_in, v_out) >= 0.99


@pytest.mark.xfail(strict=True, reason="the ELBO leaves Q on the unobserved velocity free: large everywhere")
def test_elbo_sigma_is_higher_inside_the_band(elbo: TransitionGP) -> None:
    inside, outside = _inside_outside(elbo, PRICED["cartpole_gusty"])
    assert _ratio(inside, outside) >= 4.0, (np.median(inside), np.median(outside))


def test_the_elbo_gp_keeps_its_mean_at_zero(elbo: TransitionGP) -> None:
    z, u = _points(-1.0, 1.0, 4)
    assert torch.count_nonzero(elbo.mean_correction(z, u)) == 0
    assert torch.count_nonzero(elbo.gpytorch_mean(z, u)) == 0
