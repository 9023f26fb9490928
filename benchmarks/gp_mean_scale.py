"""How large is the free-mean GP's correction μ_f against the simple model's own step, per state dimension?

The `gp-mean` variant adds the GP's posterior mean μ_f(z, u) to the simple model's prediction. This restores
finished runs' GPs and evaluates, at states and actions the simple model samples for its perception data
(``sample_rollout_inputs``: the states a task visits, the actions uniform in their bounds), the median and 90th
percentile of |μ_f| and the median σᶻ per state dimension, beside the median one-step change |f̂_ρ(z, u) − z|
of the model at the run's final ρ. A correction as large as the step itself rewrites the dynamics there.

    ./dev python benchmarks/gp_mean_scale.py RUN_DIR [RUN_DIR ...] [--states 2000] [--write]

``--write`` records the section "Size of the free mean" in docs/results/tether.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun, learned_dynamics  # noqa: E402


def fmt(values: torch.Tensor) -> str:
    return " / ".join(f"{v:.3f}" for v in values.tolist())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished run directories of variants with a GP")
    parser.add_argument("--states", type=int, default=2000, help="sampled (z, u) pairs")
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    names = None
    rows = []
    for path in args.runs:
        run = FinishedRun(path)
        if not run.has_gp:
            raise SystemExit(f"{path} is a {run.config.variant} run: it has no GP")
        model = run.pairing.model
        names = names or model.state_names
        z0, actions = model.sample_rollout_inputs(np.random.default_rng(0), args.states, 1)
        z = torch.as_tensor(z0, dtype=torch.float64)
        u = torch.as_tensor(actions[:, 0], dtype=torch.float64)
        step = (learned_dynamics(model, run.state)(z, u) - z).abs()
        gp = run.controller(0).gp
        mean = gp.mean_correction(z.float(), u.float()).double().abs()
        sigma = gp.variance(z.float(), u.float()).double().sqrt()
        rows.append(
            f"| `{path.parent.name}/{path.name}` | {run.config.gp.objective} | {fmt(step.median(0).values)} | "
            f"{fmt(mean.median(0).values)} | {fmt(mean.quantile(0.9, 0))} | {fmt(sigma.median(0).values)} |"
        )
    lines = [
        f"At {args.states} states and actions sampled by the simple model (seed 0), per state dimension "
        f"({' / '.join(names or ())}):",
        "",
        "| run | GP objective | model's step \\|f̂_ρ(z, u) − z\\|, median | \\|μ_f\\|, median | \\|μ_f\\|, p90 | σᶻ, median |",
        "|---|---|---|---|---|---|",
        *rows,
    ]
    publish("Size of the free mean", lines, "results/tether.md", load, args.write)


if __name__ == "__main__":
    main()
