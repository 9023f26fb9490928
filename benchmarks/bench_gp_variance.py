"""GP predictive variance at the 40,000 points of one MPPI command (K = 1000 × T = 40), four ways.

    ./dev python -m benchmarks.bench_gp_variance [--inducing 200] [--fit-iterations 100] [--repeats 5] [--threads 0] [--write]

A TransitionGP (n = 5 outputs, input z, u: d = 6, 200 inducing points) is first *fitted* on cart-pole data, so
that S and the hyper-parameters are a real posterior's, not random ones (the low-rank error depends on them):
20 simple-model rollouts of 50 steps, with extra process noise on the velocities where the cart is right of
the origin, observed with σʸ = 0.02. The 40,000 query points are the states of 1000 simple-model rollouts of
40 random actions from filtered states of the data, as MPPI would visit. Then it times gpytorch's predictive
variance, the exact cached path (float64 and float32) and the low-rank path at a few ranks, and reports each
path's max relative error against the float64 exact path over all 40,000 × 5 values. ``--write`` records
the table in docs/performance.md (section "GP predictive variance").
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch

from benchmarks._report import publish
from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory

F64 = torch.float64


def make_data(model, dyn, rho: torch.Tensor, rng: np.random.Generator, episodes: int, steps: int) -> list[Trajectory]:
    z0, actions = model.sample_rollout_inputs(rng, episodes, steps)
    z = torch.as_tensor(z0, dtype=F64)
    u = torch.as_tensor(actions, dtype=F64)
    m = model.observation_dim
    states = []
    for t in range(steps):
        states.append(z)
        z = dyn(z, u[:, t], rho)
        noisy = torch.as_tensor(rng.normal(0.0, 0.05, (episodes, z.shape[-1])), dtype=F64)
        noisy[:, :m] = 0.0
        z = z + noisy * (states[-1][:, :1] > 0)  # the simple model is wrong right of the origin
    states = torch.stack(states, 1).numpy()
    trajs = []
    for i in range(episodes):
        mu = states[i, :, :m] + rng.normal(0.0, 0.02, (steps, m))
        trajs.append(Trajectory(mu, np.full((steps, m), 0.02**2), actions[i]))
    return trajs


def rollout_points(model, dyn, rho, trajs, rng, samples: int, horizon: int) -> tuple[torch.Tensor, torch.Tensor]:
    """States and actions of ``samples`` random-action rollouts of ``horizon`` steps, flat [K·T, ·]."""
    n, m = model.state_dim, model.observation_dim
    start = np.stack([t.mu_y[rng.integers(len(t))] for t in (trajs[i] for i in rng.integers(len(trajs), size=samples))])
    z = torch.zeros(samples, n, dtype=F64)
    z[:, :m] = torch.as_tensor(start)
    lo, hi = np.asarray(model.control_lower), np.asarray(model.control_upper)
    u = torch.as_tensor(rng.uniform(lo, hi, (samples, horizon, len(lo))), dtype=F64)
    zs = []
    for t in range(horizon):
        zs.append(z)
        z = dyn(z, u[:, t], rho)
    return torch.stack(zs, 1).reshape(-1, n), u.reshape(-1, len(lo))


def timed(fn: Callable[[], torch.Tensor], repeats: int) -> tuple[float, torch.Tensor]:
    out = fn()  # warm-up (and the value)
    times = []
    for _ in range(repeats):
        tick = time.perf_counter()
        fn()
        times.append(time.perf_counter() - tick)
    return statistics.median(times), out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--model", default="cartpole")
    parser.add_argument("--inducing", type=int, default=200)
    parser.add_argument("--samples", type=int, default=1000)
    parser.add_argument("--horizon", type=int, default=40)
    parser.add_argument("--fit-iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ranks", type=int, nargs="+", default=[8, 16, 32, 64])
    parser.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args()
    if args.threads > 0:
        torch.set_num_threads(args.threads)

    load_before = os.getloadavg()[0]
    model = load_plugins().model(args.model)
    dyn = SymbolicDynamics.from_model(model)
    rho = torch.as_tensor(model.nominal_parameters, dtype=F64)
    rng = np.random.default_rng(0)
    trajs = make_data(model, dyn, rho, rng, episodes=20, steps=50)
    cfg = GPConfig(inducing_points=args.inducing, iterations=args.fit_iterations, batch_windows=16, observation_samples=2)
    gp = TransitionGP.create(model.state_dim, model.control_dim, cfg, False, "cpu", F64)
    fit = gp.fit(trajs, lambda z, u: dyn(z, u, rho), FilterConfig(), model.unobserved_initial_std, torch.Generator().manual_seed(0))
    print(f"fit: {fit['iterations']} Adam steps on {fit['windows']} windows in {fit['time_s']:.1f} s "
          f"(loss {fit['loss_initial']:.3f} → {fit['loss_final']:.3f})")
    z, u = rollout_points(model, dyn, rho, trajs, rng, args.samples, args.horizon)
    z32, u32 = z.float(), u.float()
    points = z.shape[0]

    rows: list[tuple[str, float, float, str]] = []
    with torch.inference_mode():
        t_ref, ref = timed(lambda: gp.gpytorch_variance(z, u), 1)
        t_exact, exact = timed(lambda: gp.variance_exact(z, u), args.repeats)
        gap = float(((ref - exact).abs()).max())
        rows.append(("gpytorch predictive variance (float64)", t_ref, float(((ref - exact).abs() / exact).max()), "reference"))
        rows.append(("exact cached, float64", t_exact, 0.0, f"max abs diff to gpytorch {gap:.1e}"))
        t32, v32 = timed(lambda: gp.variance_exact(z32, u32), args.repeats)
        rows.append(("exact cached, float32", t32, float(((v32.double() - exact).abs() / exact).max()), ""))
        for rank in args.ranks:
            t_lr, v_lr = timed(lambda r=rank: gp.variance_lowrank(z32, u32, r), args.repeats)
            err = float(((v_lr.double() - exact).abs() / exact).max())
            bound = gp.lowrank_error_bound(rank)
            rel_bound = float((bound / exact.min(0).values).max())
            rows.append((f"low-rank r={rank}, float32", t_lr, err, f"bound {rel_bound:.1e} (abs ≤ {float(bound.max()):.1e})"))

    eig = gp._lowrank.eigenvalues.abs()  # noqa: SLF001 - the benchmark reports the spectrum it truncates
    spectrum = ", ".join(f"{float(eig[:, r - 1].max()):.1e}" for r in (1, 8, 16, 32, 64, 128) if r <= eig.shape[1])
    table = ["| path | median time (ms) | max relative error | note |", "|---|---:|---:|---|"]
    table += [f"| {name} | {t * 1e3:.1f} | {err:.1e} | {note} |" for name, t, err, note in rows]
    lowrank = [(name, err) for name, _, err, _ in rows if name.startswith("low-rank")]
    best = min(lowrank, key=lambda r: r[1]) if lowrank else ("none", float("nan"))
    verdict = (
        f"Reading: float32 costs {rows[2][2]:.0e} relative error for a {t_exact / t32:.1f}x speed-up over float64. "
        f"The best low-rank path measured ({best[0]}) is {best[1]:.0%} off somewhere, because the fitted S − I has no "
        "small set of dominant directions (spectrum above), so `GPConfig.fast_variance` stays `exact` by default. "
        "Its time barely falls with the rank: the kernel features e(x) (an [n, N, M] exponent and exp) dominate, "
        "so the next lever is fewer features per point, not a smaller M."
    )
    body = f"""
{points:,} query points (K = {args.samples} × T = {args.horizon} simple-model rollouts), n = {model.state_dim} outputs,
input dim {model.state_dim + model.control_dim}, {args.inducing} inducing points per output, posterior fitted on cart-pole data
({fit['iterations']} Adam steps, {fit['time_s']:.1f} s). Errors are relative to the exact cached float64 path, max over all
{points:,} × {model.state_dim} values; the low-rank bound is (s + jitter)·max|λ_dropped| divided by the smallest exact variance.

{chr(10).join(table)}

Largest |λ| of S − I (whitened) at ranks 1, 8, 16, 32, 64, 128 (max over outputs): {spectrum}.

{verdict}

"""
    publish("GP predictive variance", body.strip().splitlines(), "performance.md", load_before, args.write)


if __name__ == "__main__":
    main()
