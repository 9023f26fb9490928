"""System identification: our IPOPT solve against the paper's gradient ascent (Adam, lr 1e-2) on the same windows.

    ./dev python -m benchmarks.bench_sysid [--trajectories 8] [--steps 58] [--window 20] [--adam-steps 300] [--write]

Synthetic cart-pole episodes (the model's own random actions, ρ_true = [1.6, 0.35, 0.4], y observed with 1 cm
noise and σʸ = 1 cm) are cut into windows; :func:`lvspc_core.learning.sysid.identify` fits ρ and the windows'
initial states with IPOPT. Adam then minimises the *same* negative log-likelihood (torch rollouts of the same
SymbolicDynamics, float64) from the same start (nominal ρ, initial states = μʸ with zero velocities), with ρ
projected into its box after each step. Reported: time, NLL and the largest relative ρ error of each.
``--write`` records the table in docs/performance.md (section "System identification").
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np
import torch

from benchmarks._report import publish
from lvspc_core.config import SysIdConfig
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.learning.sysid import identify, select_windows, split_windows
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory

RHO_TRUE = np.array([1.6, 0.35, 0.4])
NOISE = 0.01


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trajectories", type=int, default=8)
    parser.add_argument("--steps", type=int, default=58)
    parser.add_argument("--window", type=int, default=20)
    parser.add_argument("--adam-steps", type=int, default=300)
    parser.add_argument("--lr", type=float, default=1e-2)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    model = load_plugins().model("cartpole")
    dyn = SymbolicDynamics.from_model(model)
    rng = np.random.default_rng(args.seed)
    z0, u = model.sample_rollout_inputs(rng, args.trajectories, args.steps)
    z = dyn.rollout(torch.tensor(z0), torch.tensor(u), torch.tensor(RHO_TRUE)).numpy()[:, : args.steps]
    m = model.observation_dim
    data = []
    for i in range(args.trajectories):
        y = z[i, :, :m] + NOISE * rng.standard_normal((args.steps, m))
        data.append(Trajectory(y, np.full_like(y, NOISE**2), u[i]))
    cfg = SysIdConfig(window=args.window, max_iterations=200)
    load_before = os.getloadavg()[0]
    result = identify(model, data, cfg, model.nominal_parameters)
    err = lambda rho: float(np.max(np.abs(rho - RHO_TRUE) / RHO_TRUE))  # noqa: E731
    rows = [("IPOPT (lvspc sysid)", f"{result.iterations} (ρ free) after the ρ-fixed continuation", result.time_s,
             result.nll_after, err(result.rho))]
    print(rows[0])

    windows, _, _ = select_windows(split_windows(data, args.window), cfg.uncertainty_threshold, cfg.max_windows)
    mu = torch.tensor(np.stack([w.mu_y for w in windows]))
    sigma = torch.tensor(np.stack([w.sigma_y for w in windows]))
    actions = torch.tensor(np.stack([w.u for w in windows]))
    constant = float(torch.sum(torch.log(sigma)) + 0.5 * math.log(2 * math.pi) * sigma.numel())
    lower, upper = (torch.tensor(b) for b in model.parameter_bounds)
    rho = torch.tensor(model.nominal_parameters, requires_grad=True)
    start = torch.zeros(len(windows), model.state_dim, dtype=torch.float64)
    start[:, :m] = mu[:, 0]
    start.requires_grad_(True)
    optimiser = torch.optim.Adam([rho, start], lr=args.lr)
    checkpoints = {c for c in (50, 100, 200, 500, 1000, 2000) if c < args.adam_steps} | {args.adam_steps}
    tick = time.perf_counter()
    for step in range(1, args.adam_steps + 1):
        optimiser.zero_grad()
        y_hat = dyn.rollout(start, actions, rho)[..., :m]
        nll = 0.5 * torch.sum(((y_hat - mu) / sigma) ** 2)
        nll.backward()
        optimiser.step()
        with torch.no_grad():
            rho.copy_(torch.clamp(rho, lower, upper))
        if step in checkpoints:
            rows.append((f"Adam lr {args.lr:g} (paper)", str(step), time.perf_counter() - tick,
                         float(nll.detach()) + constant, err(rho.detach().numpy())))
            print(rows[-1])
    lines = [
        f"{len(windows)} windows of L = {args.window} from {args.trajectories} synthetic cart-pole episodes of "
        f"{args.steps} steps (ρ_true = {RHO_TRUE.tolist()}, start at nominal ρ = {model.nominal_parameters.tolist()}, "
        f"σʸ = 1 cm), the same NLL for both. ρ error: max over parameters of |ρ − ρ_true| / ρ_true.",
        "",
        "| optimiser | iterations | time (s) | NLL | max relative ρ error |",
        "|---|---|---:|---:|---:|",
        *[f"| {name} | {its} | {t:.1f} | {nll:.1f} | {e:.3f} |" for name, its, t, nll, e in rows],
    ]
    publish("System identification", lines, "performance.md", load_before, args.write)


if __name__ == "__main__":
    main()
