"""How large is the cost's β·σ term against its other terms, on the states a run visited?

Loads a run directory, finished or interrupted (its config, its fitted GP and its data D), evaluates the
GP's one-step standard deviation σᶻ at every visited (μʸ, u) of D, and the task cost's per-step terms there with
β = the run's β_max; then σᶻ at the task's goal state (u = 0), which a run has rarely visited early on, and
what that difference weighs in MPPI: β · Δ‖σᶻ‖ · T / λ over a horizon, in nats of the samples' weights; and
σᶻ at the visited states with their actions scaled by 0, 1 and 2 (does the term favour slow plans?).
Needs a simple model observed whole (z = y, C = I, as the rigid link), because D holds μʸ only. Prints the
table; with ``--write`` it becomes the "Uncertainty term" section of docs/results/<FILE>.

    ./dev python benchmarks/uncertainty_scale.py /work/runs/rope_l01/full/seed-0 --write rope.md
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

from lvspc_core.learning.gp import TransitionGP  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.results import RunDirectory  # noqa: E402
from lvspc_core.runner import cost_weights  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", type=Path, help="a finished run directory of a variant with a GP")
    parser.add_argument("--write", metavar="FILE", help="record the section in docs/results/FILE")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    config = RunDirectory(args.run).load_config()
    pairing = load_plugins(strict=True).pairing(config.model, config.env)
    model = pairing.model
    if model.observation_dim != model.state_dim:
        raise SystemExit(f"{model.name} observes {model.observation_dim} of {model.state_dim} state entries: D does not hold z")
    state = torch.load(args.run / "state.pt", weights_only=False)
    if state["controller"]["gp"] is None:
        raise SystemExit(f"{args.run} has no fitted GP (variant {config.variant})")
    gp = TransitionGP.create(model.state_dim, model.control_dim, config.gp, config.variant == "gp-mean", "cpu", torch.float32)
    gp.load_state_dict(state["controller"]["gp"])
    z = torch.tensor(np.concatenate([np.asarray(t["mu_y"]) for t in state["data"]]), dtype=torch.float32)
    u = torch.tensor(np.concatenate([np.asarray(t["u"]) for t in state["data"]]), dtype=torch.float32)
    sigma = gp.variance(z, u).sqrt()
    beta, temperature = cost_weights(config, pairing.cost)
    env = pairing.env.factory()
    try:
        task = env.test_tasks()[0]
    finally:
        env.close()
    cost = pairing.cost.factory(task, torch.device("cpu"), torch.float32)
    terms = cost.terms(z.unsqueeze(1), sigma.unsqueeze(1), u.unsqueeze(1), beta)  # each state its own 1-step trajectory
    norm = torch.linalg.vector_norm(sigma, dim=-1)
    q = [float(norm.quantile(p)) for p in (0.1, 0.5, 0.9)]
    at_goal = float(torch.linalg.vector_norm(gp.variance(cost.goal_state()[None], torch.zeros(1, model.control_dim)).sqrt()))
    prior = float(gp.svgp.covar_module.outputscale.detach().sum().sqrt())
    horizon = config.mppi.horizon
    extra = beta * (at_goal - q[1]) * horizon  # over one horizon, against the median visited state
    # The same visited states under the actions taken, scaled: does the term favour slower or faster plans?
    by_speed = {
        scale: float(torch.linalg.vector_norm(gp.variance(z, scale * u).sqrt(), dim=-1).median()) for scale in (0.0, 1.0, 2.0)
    }
    faster = beta * (by_speed[2.0] - by_speed[1.0]) * horizon
    lines = [
        f"Run `{args.run}` ({config.model}/{config.env}, {config.variant}, seed {config.seed}, "
        f"{len(state['data'])} episodes), its GP at the {len(z)} visited (μʸ, u) of D, the cost of the first test "
        f"task at β = β_max = {beta:g}:",
        "",
        f"One-step ‖σᶻ‖: 10th / 50th / 90th percentile {q[0]:.4f} / {q[1]:.4f} / {q[2]:.4f}; at the goal state "
        f"{at_goal:.4f}; the GP's prior level √(Σ outputscale) {prior:.4f}.",
        "",
        f"A plan that stays at the goal state for the whole horizon (T = {horizon}) instead of on visited states pays "
        f"β · Δ‖σᶻ‖ · T = {extra:.3g} more, which with MPPI's λ = {temperature:g} is "
        f"{extra / temperature:.3g} nats of its weight.",
        "",
        "Median ‖σᶻ‖ at the visited states with their actions scaled by 0 / 1 / 2: "
        + " / ".join(f"{v:.4f}" for v in by_speed.values())
        + f". A plan twice as fast as the visited ones pays β · Δ · T = {faster:.3g}, {faster / temperature:.3g} nats.",
        "",
        "| cost term | mean per step | std over the visited states |",
        "|---|---:|---:|",
        *[f"| {name} | {float(v.mean()):.4g} | {float(v.std()):.4g} |" for name, v in terms.items()],
    ]
    publish("Uncertainty term", lines, f"results/{args.write}" if args.write else "", load, bool(args.write))


if __name__ == "__main__":
    main()
