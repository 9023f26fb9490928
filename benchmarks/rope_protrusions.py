"""What makes a snag hold the rope? True-state rigid-link MPPI on other protrusion geometries.

The paper's rigid-link-only controller fails by snagging in about half its episodes; ours succeeds in ~0.86,
with the rope on a protrusion in every episode (docs/results/rope.md). This asks whether the protrusions'
geometry is what our task lacks, without perception in the way: MPPI plans on the env's true gripper
positions (``rope_oracle.episode``: K = 1000, T = 40, the registered λ, β = 0) on the 10 test tasks of
``RopeEnv(obstacles=layout.obstacles(x, length, depth))``, the cost checking collisions against the same
boxes. Per geometry: the success, the steps of the successes, how long the rope lay on a protrusion, the
failures still on one at the end, and the grippers' lag behind their targets on snagged and free steps.
That lag is what the GP could see of a snag: z is the grippers, so a snag enters the simple model's
prediction error only if it holds them back.

    ./dev python benchmarks/rope_protrusions.py --protrusions 0.06:0.04:0.02 0.025:0.05:0.03 [--arms registered iiwa]
        [--goals 0.09:0.05 0.06:0.03] [--tasks 10] [--write]

``X:LENGTH:DEPTH`` (m): the protrusions centred at x = ∓X on the front and back faces, LENGTH long in x,
reaching DEPTH into the 8 cm slot; ``0.06:0.04:0.02`` is the task's. ``--goals HEIGHT:RADIUS`` (m) moves the
goal (the rope's centre at x = z = 0) down the slot; ``0.09:0.05`` is the task's: a goal below the protrusions
(their underside is at 0.16 m) makes the rope pass them. ``--write`` records the section
"Protrusion geometry at the true state" in docs/results/rope.md, or "Deeper goals at the true state" where
``--goals`` names other goals than the task's.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from rope_oracle import episode  # noqa: E402

from lvspc_core.plugins import load_plugins  # noqa: E402
from lvspc_core.symbolic import SymbolicDynamics  # noqa: E402
from lvspc_rope import layout  # noqa: E402
from lvspc_rope.env import ARM_JOINTS, IIWA_TORQUE_LIMITS, JOINT_FORCE, RopeEnv  # noqa: E402

TASK_GEOMETRY = "0.06:0.04:0.02"
TASK_GOAL = f"{layout.GOAL[1]:g}:{layout.GOAL_RADIUS:g}"
#: ``--arms`` choices: the position controllers' force limit per joint
ARMS = {"registered": (JOINT_FORCE,) * ARM_JOINTS, "iiwa": IIWA_TORQUE_LIMITS}


def geometry(text: str) -> tuple[float, float, float]:
    """``X:LENGTH:DEPTH`` → (x, length, depth), checked by ``layout.obstacles``."""
    try:
        x, length, depth = (float(v) for v in text.split(":"))
        layout.obstacles(x, length, depth)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: give X:LENGTH:DEPTH in metres, e.g. {TASK_GEOMETRY} ({err})") from None
    return x, length, depth


def goal(text: str) -> tuple[float, float]:
    """``HEIGHT:RADIUS`` → (height, radius), checked by ``layout.check_goal`` (the goal at x = z = 0)."""
    try:
        height, radius = (float(v) for v in text.split(":"))
        layout.check_goal((0.0, height, 0.0), radius)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: give HEIGHT:RADIUS in metres, e.g. {TASK_GOAL} ({err})") from None
    return height, radius


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--protrusions", type=geometry, nargs="+", default=[geometry(TASK_GEOMETRY)], metavar="X:LENGTH:DEPTH")
    parser.add_argument("--goals", type=goal, nargs="+", default=[goal(TASK_GOAL)], metavar="HEIGHT:RADIUS")
    parser.add_argument("--tasks", type=int, default=10, help="first N of the env's test tasks")
    parser.add_argument(
        "--arms", nargs="+", choices=sorted(ARMS), default=["registered"],
        help="joint force limits: the env's (300 N·m each) and/or the real iiwa's (176-40 N·m)",
    )
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/rope.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    pairing = load_plugins(strict=True).pairing("rigid_link", "rope")
    dyn = SymbolicDynamics.from_model(pairing.model)
    lines = [
        f"True-state MPPI (K = 1000, T = 40, λ = {pairing.cost.temperature}, β = 0, the rigid-link model, the cost's "
        f"collision check on the same boxes), the first {args.tasks} test tasks, {pairing.env.max_steps}-step limit, "
        "per protrusion geometry. *Snagged*: steps with the rope on a protrusion. *Lag*: ‖gripper targets − "
        "grippers‖ (both arms, m), median [max] over the steps. *Lowest link centre*: the grippers' midpoint's lowest "
        "height in an episode; the protrusions span 0.16–0.20 m, 0.15–0.21 m inflated by the rope's radius.",
        "",
        "| protrusions x : length : depth (m) | arms | goal height : radius (m) | success | median steps of successes | snagged steps (median per episode) | "
        "failures on a protrusion at the end | lowest link centre, median [min] (m) | lag on snagged steps | lag on free steps | wall time (s) |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    runs = ((g, a, h) for g in args.protrusions for a in args.arms for h in args.goals)
    for (x, length, depth), arms, (height, radius) in runs:
        env = RopeEnv(
            pairing.env.image_spec.height, obstacles=layout.obstacles(x, length, depth), joint_forces=ARMS[arms],
            goal=(0.0, height, 0.0), goal_radius=radius,
        )
        tick = time.perf_counter()
        try:
            outcomes = [episode(pairing, dyn, env, task, pairing.cost.temperature, i, None, []) for i, task in enumerate(env.test_tasks()[: args.tasks])]
        finally:
            env.close()
        wall = time.perf_counter() - tick
        steps = [o.steps for o in outcomes if o.reached]
        held = sum(not o.reached and o.snagged[-1] for o in outcomes)
        snag_lag = np.array([lag for o in outcomes for lag, s in zip(o.lag, o.snagged) if s])
        lowest = np.array([min(o.link_height) for o in outcomes])
        free_lag = np.array([lag for o in outcomes for lag, s in zip(o.lag, o.snagged) if not s])

        def lag(values: np.ndarray) -> str:
            return f"{np.median(values):.4f} [{values.max():.4f}]" if values.size else "—"

        name = f"{x:g} : {length:g} : {depth:g}" + (" (the task's)" if (x, length, depth) == geometry(TASK_GEOMETRY) else "")
        aim = f"{height:g} : {radius:g}" + (" (the task's)" if (height, radius) == goal(TASK_GOAL) else "")
        lines.append(
            f"| {name} | {arms} | {aim} | {len(steps)} / {len(outcomes)} | {statistics.median(steps) if steps else float('nan'):.0f} | "
            f"{statistics.median(sum(o.snagged) for o in outcomes):.0f} | {held} / {len(outcomes) - len(steps)} | "
            f"{np.median(lowest):.3f} [{lowest.min():.3f}] | {lag(snag_lag)} | {lag(free_lag)} | {wall:.0f} |"
        )
        print(lines[-1], flush=True)
    title = "Protrusion geometry at the true state" if args.goals == [goal(TASK_GOAL)] else "Deeper goals at the true state"
    publish(title, lines, "results/rope.md", load, args.write)


if __name__ == "__main__":
    main()
