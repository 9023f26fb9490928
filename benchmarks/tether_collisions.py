"""Why do tether episodes end in a collision? Each one, classified at the touch, for finished controllers.

Tether collisions are nearly all the failures of the learned controllers (docs/results/tether.md). This
restores finished runs' controllers (ensemble, final ρ, GP), evaluates each on the env's test tasks with the
controller seeds given, records every decision (belief, optimised plan and its one-step σᶻ) beside the env's
true state, and classifies every tether collision by what the simple model could have known:

* **bent**: at the touch, the straight pole from the true cart pivot to the true mass clears the target: only
  the real tether's bend touched it. The cart-pole cannot represent that; the paper's answer is the GP's σᶻ.
* **unforeseen**: the straight pole at the true state touches too, but the last plan, from the belief, kept
  it clear (its mean rollout had no touch within the horizon): the belief or the predicted motion was wrong.
* **foreseen**: the last plan itself predicted the touch: MPPI found no clear plan (momentum or the sampling).

For each class it reports how far the belief's mass was from the true mass at the last decision, the tether's
extension at the touch, and the GP's one-step ‖σᶻ_pos‖ along the last five plans before the touch beside its
value along every plan of the successful episodes (does the uncertainty mark what comes?).

    ./dev python benchmarks/tether_collisions.py RUN_DIR [RUN_DIR ...] --seeds 0 1 [--beta B] [--slack W@T] [--write]

``--slack W@T`` evaluates with the task cost's slack term at weight W and tension threshold T (m/s²) instead
of the registered ones (``W@T`` = ``0@0``: no slack term, the cost before lvspc-tether 0.3.0).

``--write`` records the section "Why episodes collide" in docs/results/tether.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import statistics
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun, Observed  # noqa: E402
from tether_cost_settings import cost_with  # noqa: E402

from lvspc_core.runner import evaluation_seed  # noqa: E402
from lvspc_tether import shapes  # noqa: E402
from lvspc_tether.env import COLLISION  # noqa: E402

CLASSES = ("bent", "unforeseen", "foreseen")
#: Decisions before the touch whose plans' σᶻ are averaged.
LAST_PLANS = 5


def sigma_norm(frame: dict[str, Any], entries: tuple[int, ...]) -> float:
    """Mean over a plan's steps of the one-step ‖σᶻ‖ on the cost's σ entries."""
    return float(np.linalg.norm(frame["plan_sigma"][:, list(entries)], axis=1).mean())


def classify(frames: list[dict[str, Any]], infos: list[dict[str, Any]], cost: Any) -> dict[str, Any]:
    """The class of one collision episode and its figures (``infos[t]`` is the truth ``frames[t]`` acted on)."""
    hit = infos[-1]
    goal = np.asarray(hit["task"]["goal"], dtype=float)
    straight = bool(shapes.pole_hits_target(hit["cart_position"], hit["mass_position"], goal, hit["task"]["radius"]))
    plan = torch.as_tensor(frames[-1]["plan"], dtype=cost.dtype)
    foreseen = bool(cost.collides(plan).any())
    label = "bent" if not straight else ("foreseen" if foreseen else "unforeseen")
    error = float(np.linalg.norm(frames[-1]["belief"][1:3] - infos[-2]["mass_position"]))
    return {"class": label, "error": error, "extension": float(hit["tether_extension"])}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished cartpole/tether run directories")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="controller seeds per run")
    parser.add_argument("--beta", type=float, help="the uncertainty weight (default: each run's β_max)")
    parser.add_argument("--slack", metavar="W@T", help="the slack term's weight and tension threshold (default: the registered)")
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    counts: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in CLASSES}
    calm: list[float] = []
    episodes = 0
    for path in args.runs:
        run = FinishedRun(path)
        beta = run.summary["beta_max"] if args.beta is None else args.beta
        for seed in args.seeds:
            controller = run.controller(seed)
            if args.slack:
                weight, tension = (float(v) for v in args.slack.split("@"))
                knobs = {"slack_weight": weight, "slack_tension": tension}
                controller.cost_spec = dataclasses.replace(controller.cost_spec, factory=functools.partial(cost_with, knobs))
            env = Observed(run.pairing.env.factory())
            try:
                for i, task in enumerate(env.test_tasks()):
                    cost = controller.cost_spec.factory(task, "cpu", torch.float32)
                    entries = tuple(getattr(cost, "sigma_entries", range(run.pairing.model.state_dim)))
                    result = controller.rollout(env, task, evaluation_seed(i), beta, run.config.max_steps or env.max_steps, record=True)
                    episodes += 1
                    reasons[result.failure_reason or "success"] += 1
                    if run.has_gp and result.success:
                        calm.extend(sigma_norm(f, entries) for f in result.frames)
                    if result.failure_reason != COLLISION:
                        continue
                    row = classify(result.frames, env.infos, cost)
                    row["sigma"] = statistics.mean(sigma_norm(f, entries) for f in result.frames[-LAST_PLANS:]) if run.has_gp else None
                    rows[row["class"]].append(row)
                    counts[row["class"]] += 1
                    print(f"{path.name}/{run.config.variant} seed {seed} task {i}: {row}", flush=True)
            finally:
                env.close()

    collisions = sum(counts.values())
    lines = [
        f"Controllers: {', '.join(f'`{p}`' for p in args.runs)}; controller seeds {', '.join(map(str, args.seeds))}; "
        f"β = {'each run’s β_max' if args.beta is None else args.beta}; slack term {args.slack or 'as registered'} (weight@tension); "
        f"{episodes} test episodes, "
        f"outcomes {dict(reasons)}.",
        "",
        "| class | collisions | median mass error at the last decision (m) | median tether extension at the touch | "
        f"mean one-step ‖σᶻ_pos‖ over the last {LAST_PLANS} plans (m) |",
        "|---|---:|---:|---:|---:|",
    ]
    for name in CLASSES:
        group = rows[name]
        sig = [r["sigma"] for r in group if r["sigma"] is not None]
        lines.append(
            f"| {name} | {len(group)} / {collisions} | "
            f"{statistics.median(r['error'] for r in group) if group else float('nan'):.3f} | "
            f"{statistics.median(r['extension'] for r in group) if group else float('nan'):.3f} | "
            f"{statistics.mean(sig) if sig else float('nan'):.4f} |"
        )
    if calm:
        lines += ["", f"Along every plan of the successful episodes the mean one-step ‖σᶻ_pos‖ is {statistics.mean(calm):.4f} m "
                  f"(median {statistics.median(calm):.4f}, p90 {float(np.percentile(calm, 90)):.4f})."]
    publish("Why episodes collide", lines, "results/tether.md", load, args.write)


if __name__ == "__main__":
    main()
