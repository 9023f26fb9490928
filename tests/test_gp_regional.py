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
that prices the positions only is blind to a force error. The same fit with a mean the filter uses and
training moves (the ``gp-mean`` variant's; for the full variant that is the zero-mean constraint removed)
learns the force as μ_f and keeps less of it in σ: ratio 1.31–3.21 (AUC 0.63–1.000) over seeds 0–7. Leaving
the variational mean trainable alone changes nothing: with ``free_mean=False`` the predictive leaves m out, so
m gets no gradient but the KL's, which is 0 at m = 0.

With ``elbo`` (the fixture's 60 iterations, seeds 0–7) σ_v is large everywhere: 0.67–0.93 m/s in the band,
0.58–0.70 outside (ratio 1.04–1.36, AUC 0.61–0.89); σ_p rises a little (ratio 1.10–1.17, AUC 0.60–0.74). The
ELBO over the filtering distribution leaves Q on unobserved states free (lvspc_core/learning/gp.py). It is not
the objective the runs use; its check is an expected failure.

Reproduce the numbers per seed (about 10 s per fit): ``./dev python tests/test_gp_regional.py 0 1 2 3 4 5 6 7``.
"""

from __future__ import annotations

import sys

import numpy as np
import pytest
import torch

from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.diagnostics.regional_sigma import Contrast, contrast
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


def _fit(objective: str, iterations: int, seed: int = 0, free_mean: bool = False) -> TransitionGP:
    """The full variant's GP (zero mean; ``free_mean``: the gp-mean variant's), fitted as the runner's learn step
    does, on the data of ``seed``."""
    cfg = GPConfig(
        inducing_points=32, iterations=iterations, window=20, batch_windows=16, observation_samples=1, objective=objective
    )
    gp = TransitionGP.create(2, 1, cfg, free_mean=free_mean, device="cpu", dtype=F64)
    gp.fit(_trajectories(seed), _simple, FilterConfig(), 1.0, generator=torch.Generator().manual_seed(seed))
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


def _band_contrast(gp: TransitionGP, entries: tuple[int, ...]) -> Contrast:
    """Priced σ in the middle of the band against left and right of it (0.4 and 0.2 m clear of its edges, for
    the kernel's reach)."""
    inside = _priced_sigma(gp, entries, 0.25, 0.55, 1)
    outside = np.concatenate([_priced_sigma(gp, entries, -0.9, -0.2, 2), _priced_sigma(gp, entries, 0.8, 0.95, 3)])
    return contrast(inside, outside)


def test_the_zero_mean_gp_marks_the_band_in_the_sigma_the_gusty_cost_prices(marginal: TransitionGP) -> None:
    """The property itself, with the runs' objective: σᶻ up where the model is wrong, the mean exactly zero.

    The ratio's threshold sits between the zero-mean GP's worst measured seed (4.95) and the free-mean GP's best
    (3.21), so the test fails when the GP may bend its predictions instead; the AUC's, below the zero-mean
    GP's worst (0.998), says σ is up at almost every state of the band, not at a few.
    """
    priced = _band_contrast(marginal, PRICED["cartpole_gusty"])
    assert priced.ratio >= 4.0 and priced.auc >= 0.99, priced
    assert 0.2 < priced.inside_median < 3.0  # of the order of the force's 1 m/s per step, not a runaway
    z, u = _points(-1.0, 1.0, 4)
    assert torch.count_nonzero(marginal.mean_correction(z, u)) == 0
    assert torch.count_nonzero(marginal.gpytorch_mean(z, u)) == 0


def test_the_marginal_gp_puts_the_force_in_the_velocity_not_in_the_position(marginal: TransitionGP) -> None:
    """What the tether cost (positions only) sees of a force error: nothing. σ_p is not higher in the band
    (measured median ratio 0.65–0.89, AUC 0.36–0.46 over seeds 0–7) while σ_v is: a force enters the position
    through the velocity one step later, and one-step σᶻ does not carry it there. A GP or a σ propagation that
    made σ_p rise in the band fails this test, and then the tether cost's choice of entries should be revisited.
    """
    position = _band_contrast(marginal, PRICED["tether"])
    assert position.ratio < 1.1 and position.auc < 0.55, position
    assert _band_contrast(marginal, (VELOCITY,)).auc >= 0.99


@pytest.mark.xfail(strict=True, reason="the ELBO leaves Q on the unobserved velocity free: large everywhere")
def test_elbo_sigma_is_higher_inside_the_band(elbo: TransitionGP) -> None:
    priced = _band_contrast(elbo, PRICED["cartpole_gusty"])
    assert priced.ratio >= 4.0 and priced.auc >= 0.99, priced


def test_the_elbo_gp_keeps_its_mean_at_zero(elbo: TransitionGP) -> None:
    z, u = _points(-1.0, 1.0, 4)
    assert torch.count_nonzero(elbo.mean_correction(z, u)) == 0
    assert torch.count_nonzero(elbo.gpytorch_mean(z, u)) == 0


def _measure(seeds: list[int]) -> None:
    """Print the band contrast per seed, fit and entry: what the thresholds above were set from."""
    torch.set_num_threads(1)
    fits = {"marginal": ("marginal", 150, False), "gp-mean marginal": ("marginal", 150, True), "elbo": ("elbo", 60, False)}
    entries = {"p": (POSITION,), "v": (VELOCITY,), "‖σ‖": (POSITION, VELOCITY)}
    print("| seed | fit | σᶻ of | inside | outside | ratio | AUC |\n|---:|---|---|---:|---:|---:|---:|")
    for seed in seeds:
        for label, (objective, iterations, free_mean) in fits.items():
            gp = _fit(objective, iterations, seed, free_mean)
            for name, index in entries.items():
                c = _band_contrast(gp, index)
                print(f"| {seed} | {label} | {name} | {c.inside_median:.4f} | {c.outside_median:.4f} | {c.ratio:.2f} | {c.auc:.3f} |", flush=True)


if __name__ == "__main__":
    _measure([int(seed) for seed in sys.argv[1:]] or [0])
