"""Is the learned Q consistent with what the filter sees? Refit a run's GP on its data set D with each objective.

For a finished run directory (its ``config.json`` and last ``state.pt``), this refits the transition GP on
all of D with the final ρ, once per objective (``GPConfig.objective``), and filters every episode of D
with y = μʸ. For Q at the floor (the simple model only) and for each fitted GP, it reports:

* √Q per state dimension, median and 90th percentile over the filtered states;
* the mean normalised innovation squared (NIS) per observed dimension,
  ``(y − C μ_t|t−1)² / (C P_t|t−1 Cᵀ + σʸ²)_ii``. A consistent filter gives ~1; a Q that is too large gives
  much less.

Usage::

    ./dev python benchmarks/gp_filter_consistency.py RUN_DIR [--objectives elbo,marginal] [--write]

``--write`` replaces the "GP filter consistency" section of docs/results/tether.md.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import fit_gp, learned_dynamics, stored_data  # noqa: E402

from lvspc_core.filtering.gpukf import GPUKF  # noqa: E402
from lvspc_core.learning.gp import TransitionModel  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.results import RunDirectory  # noqa: E402
from lvspc_core.trajectory import Trajectory  # noqa: E402

F64 = torch.float64


def consistency(flt: GPUKF, data: list[Trajectory], unobserved_std: float) -> tuple[np.ndarray, np.ndarray]:
    """(√Q per step ``[N, n]``, NIS per step ``[N, m]``) of the filter over every episode, y = μʸ."""
    m = flt.observation_dim
    roots, nis = [], []
    with torch.no_grad():
        for traj in data:
            mu = torch.as_tensor(traj.mu_y, dtype=F64)
            var = torch.as_tensor(traj.var_y, dtype=F64)
            u = torch.as_tensor(traj.u, dtype=F64)
            belief = flt.initial_belief(mu[0], var[0], unobserved_std)
            for t in range(1, len(traj)):
                pred, prop = flt.propagate(belief, u[t - 1])
                spread = pred.cov.diagonal()[:m] + var[t]
                nis.append(((mu[t] - pred.mean[:m]).square() / spread).numpy())
                roots.append(prop.noise.sqrt().numpy())
                belief = flt.update(pred, mu[t], var[t])
    return np.array(roots), np.array(nis)


def _fmt(values: np.ndarray) -> str:
    return ", ".join(f"{v:.3f}" for v in values)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("run", type=Path, help="a finished `lvspc run` directory")
    p.add_argument("--objectives", default="elbo,marginal", help="GPConfig.objective values to compare")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--write", action="store_true", help="update docs/results/tether.md")
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]

    cfg = RunDirectory(args.run).load_config()
    state = torch.load(args.run / "state.pt", weights_only=False)
    registry = load_plugins()
    model = registry.model(cfg.model)
    dynamics = learned_dynamics(model, state)
    data = stored_data(state)
    transitions = sum(len(t) - 1 for t in data)
    names = list(model.state_names)
    observed = names[: model.observation_dim]

    rows: list[tuple[str, TransitionModel | None, float]] = [("none (Q at the floor)", None, 0.0)]
    for objective in args.objectives.split(","):
        tick = time.perf_counter()
        gp = fit_gp(model, cfg, dynamics, data, objective, args.seed)
        rows.append((f"`{objective}`", gp, time.perf_counter() - tick))

    lines = [
        f"| GP objective | √Q median [{', '.join(names)}] | √Q 90th pct | mean NIS [{', '.join(observed)}] | fit (s) |",
        "|---|---|---|---|---:|",
    ]
    for label, transition, seconds in rows:
        flt = GPUKF(dynamics, model.observation_dim, cfg.filter, transition, state_dim=model.state_dim)
        roots, nis = consistency(flt, data, model.unobserved_initial_std)
        lines.append(
            f"| {label} | {_fmt(np.median(roots, 0))} | {_fmt(np.percentile(roots, 90, 0))} | "
            f"{_fmt(nis.mean(0))} | {seconds:.0f} |"
        )
    header = [
        f"Data: D of `{args.run}` ({cfg.variant}, seed {cfg.seed}, {len(data)} episodes, {transitions} "
        f"transitions), final ρ = [{_fmt(np.asarray(state['controller']['rho']))}]; each GP refitted on all of D with `{cfg.preset}` "
        f"settings ({cfg.gp.iterations} iterations, {cfg.gp.inducing_points} inducing points).",
        "",
    ]
    publish("GP filter consistency", header + lines, "results/tether.md", load_before, args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
