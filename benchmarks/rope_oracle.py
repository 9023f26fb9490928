"""Can MPPI solve the rope task with the rigid-link model when it sees the true gripper positions?

No perception, no filter, no GP: each step the env's true ``[p_L, p_R]`` is the state, MPPI (K = 1000,
T = 40, the `quick` settings) plans on the rigid-link model with the registered `rope/rigid_link` cost at
β = 0, and one action is executed. Per MPPI temperature λ: how many of the env's test tasks reach the goal
within the env's 75-step limit, and in how many steps. This is the ceiling of LVSPC's episode 0 on this pair,
and it is how the cost's λ (TaskCostSpec.temperature) was chosen. With ``--perception CHECKPOINT`` the
trained ensemble also reads every frame these episodes see, and its error against the true positions is
reported per coordinate (what LVSPC's filter would be fed). Writes the "True-state MPPI" section of
docs/rope.md with ``--write``.

    ./dev python benchmarks/rope_oracle.py --tasks 5 --temperatures 1 0.1 0.03 --write   # ~10 min loaded
    ./dev python benchmarks/rope_oracle.py --tasks 3 --temperatures 0.1 --perception ~/.cache/lvspc/perception/<rope ensemble>/ensemble.pt
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402

from lvspc_core.config import MPPIConfig  # noqa: E402
from lvspc_core.control.mppi import MPPI  # noqa: E402
from lvspc_core.perception.ensemble import Ensemble, load_ensemble  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.symbolic import SymbolicDynamics  # noqa: E402


@dataclass
class OracleEpisode:
    """One true-state MPPI episode: its outcome, and per step whether the rope touched a protrusion, how
    far the grippers were from where they were told to be (m, both arms together) and the height of their
    midpoint, the rigid link's centre (m)."""

    reached: bool
    steps: int
    snagged: list[bool] = field(default_factory=list)
    lag: list[float] = field(default_factory=list)
    link_height: list[float] = field(default_factory=list)


def episode(
    pairing, dyn: SymbolicDynamics, env, task: dict, temperature: float, seed: int, ensemble: Ensemble | None, errors: list
) -> OracleEpisode:
    """One true-state MPPI episode; with an ensemble, its (μʸ − true state, σʸ) on every frame is appended to
    ``errors``."""
    model = pairing.model
    frame, info = env.reset(seed=seed, options={"task": task})
    cost = pairing.cost.factory(info["task"], torch.device("cpu"), torch.float32)
    rho = torch.zeros(0, dtype=torch.float32)
    cfg = MPPIConfig(samples=1000, horizon=40, temperature=temperature)
    mppi = MPPI(lambda z, u: dyn(z, u, rho), model.control_lower, model.control_upper, cfg,
                torch.Generator().manual_seed(seed), "cpu", torch.float32)
    out = OracleEpisode(False, env.max_steps)
    for step in range(1, env.max_steps + 1):
        z = torch.as_tensor(info["gripper_positions"], dtype=torch.float32)
        if ensemble is not None:
            mu, var = ensemble.predict(torch.as_tensor(frame).unsqueeze(0))
            errors.append((mu[0].numpy() - z.numpy(), var[0].sqrt().numpy()))
        frame, _, terminated, truncated, info = env.step(mppi.command(z, cost, beta=0.0).numpy())
        out.snagged.append(bool(info["events"]["snagged"]))
        out.lag.append(float(np.linalg.norm(info["gripper_targets"] - info["gripper_positions"])))
        out.link_height.append(float(0.5 * (info["gripper_positions"][1] + info["gripper_positions"][4])))
        if terminated or truncated:
            out.reached, out.steps = bool(info["events"]["goal_reached"]), step
            break
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", default="rope")
    parser.add_argument("--tasks", type=int, default=5, help="first N of the env's test tasks")
    parser.add_argument("--temperatures", type=float, nargs="+", default=[1.0, 0.1, 0.03])
    parser.add_argument("--perception", metavar="CHECKPOINT", help="also report this ensemble's error on the frames")
    parser.add_argument("--write", action="store_true", help="record the result in docs/rope.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    pairing = load_plugins(strict=True).pairing("rigid_link", args.env)
    dyn = SymbolicDynamics.from_model(pairing.model)
    env = pairing.env.factory()
    tasks = env.test_tasks()[: args.tasks]
    ensemble = None
    if args.perception:
        ensemble = load_ensemble(Path(args.perception).expanduser(), pairing.model, pairing.renderer.image_spec, torch.device("cpu"))
    rows, errors = [], []
    try:
        for temperature in args.temperatures:
            tick = time.perf_counter()
            reader = ensemble if temperature == pairing.cost.temperature else None  # frames at the registered λ
            outcomes = [episode(pairing, dyn, env, task, temperature, i, reader, errors) for i, task in enumerate(tasks)]
            steps = [o.steps for o in outcomes if o.reached]
            rows.append((temperature, sum(o.reached for o in outcomes), steps,
                         sum(any(o.snagged) for o in outcomes), time.perf_counter() - tick))
            print(rows[-1], flush=True)
    finally:
        env.close()
    lines = [
        f"MPPI on the env's true gripper positions (K = 1000, T = 40, noise 0.5 × half-range, one iteration, "
        f"β = 0, the rigid-link model and the `{args.env}/rigid_link` cost; the registered λ is "
        f"{pairing.cost.temperature}), first {len(tasks)} test tasks, {env.max_steps}-step limit:",
        "",
        "| λ | goal reached | steps to the goal | episodes with a snag | wall time (s) |",
        "|---:|---:|---|---:|---:|",
    ]
    for temperature, reached, steps, snags, wall in rows:
        listed = ", ".join(map(str, steps)) or "—"
        lines.append(f"| {temperature:g} | {reached}/{len(tasks)} | {listed} | {snags} | {wall:.0f} |")
    if errors:
        err = np.stack([e for e, _ in errors])
        sigma = np.stack([s for _, s in errors])
        names = pairing.model.state_names
        mid = np.linalg.norm(0.5 * (err[:, :3] + err[:, 3:]), axis=1)
        lines += [
            "",
            f"The ensemble `{args.perception}` on the {len(err)} env frames of the λ = {pairing.cost.temperature} "
            "episodes (μʸ − true position, m):",
            "",
            "| | " + " | ".join(names) + " |",
            "|---|" + "---:|" * len(names),
            "| mean error (bias) | " + " | ".join(f"{v:+.3f}" for v in err.mean(0)) + " |",
            "| RMSE | " + " | ".join(f"{v:.3f}" for v in np.sqrt((err**2).mean(0))) + " |",
            "| mean σʸ | " + " | ".join(f"{v:.3f}" for v in sigma.mean(0)) + " |",
            "",
            f"Error of the link's midpoint (what the cost scores): median {np.median(mid):.3f} m, "
            f"90th percentile {np.percentile(mid, 90):.3f} m.",
        ]
    publish("True-state MPPI", lines, "rope.md", load, args.write)


if __name__ == "__main__":
    main()
