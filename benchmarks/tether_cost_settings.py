"""Which tether cost settings serve a finished controller best? Evaluated on held-out tasks, not the test tasks.

Tether failures are nearly all collisions of a slack tether (docs/results/tether.md, *Why episodes collide*);
the task cost's slack term and collision margin are the knobs that price them. Choosing them on the env's 10
fixed test tasks would tune to the numbers the results report, so this draws its own tasks from the env's
task distribution (``tasks.sample_task``) with a seed no run or evaluation uses, and resets the env with
seeds outside both the training and the evaluation ranges. Each finished controller (its ensemble, final ρ
and GP) runs every task under each setting with each controller seed, at the run's β_max.

    ./dev python benchmarks/tether_cost_settings.py RUN_DIR [RUN_DIR ...] --tasks 30 --seeds 0 \
        --settings registered slack_tension=-2 slack_tension=-3,slack_weight=2 [--write]

A setting is ``registered`` or comma-separated ``key=value`` of :class:`lvspc_tether.costs.CartpoleTetherCost`'s
``margin``, ``slack_weight``, ``slack_tension`` and ``stop_weight``. ``--write`` records the section "Cost settings on held-out
tasks" in docs/results/tether.md.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import os
import sys
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun  # noqa: E402

from lvspc_tether.costs import CartpoleTetherCost  # noqa: E402
from lvspc_tether.env import COLLISION  # noqa: E402
from lvspc_tether.tasks import Task, sample_task  # noqa: E402

#: Seeds of the held-out tasks and of their resets: training resets are run_seed·100003 + episode (< 10⁶ for
#: run seeds below 9), evaluations 10⁶ + task index.
HELD_OUT_TASK_SEED = 777
HELD_OUT_RESET_SEED = 5_000_000
KNOBS = ("margin", "slack_weight", "slack_tension", "stop_weight")


def setting(text: str) -> dict[str, float]:
    """``registered`` → {}; ``slack_tension=-2,margin=0.1`` → {"slack_tension": -2.0, "margin": 0.1}."""
    if text == "registered":
        return {}
    out = {}
    for item in text.split(","):
        key, _, value = item.partition("=")
        if key not in KNOBS:
            raise argparse.ArgumentTypeError(f"{item!r}: the knobs are {', '.join(KNOBS)} (or the word 'registered')")
        try:
            out[key] = float(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r}: {key} needs a number, e.g. {key}=-2") from None
    return out


def cost_with(knobs: dict[str, float], task: dict[str, Any], device: Any, dtype: torch.dtype) -> CartpoleTetherCost:
    """The registered task cost with some of its knobs changed."""
    return CartpoleTetherCost(Task.from_dict(task), device, dtype, **knobs)


def held_out_tasks(count: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(HELD_OUT_TASK_SEED)
    return [sample_task(rng).to_dict() for _ in range(count)]


def row(run: str, name: str, outcomes: Counter[str]) -> str:
    """One table row: the success, the tether collisions and the time limits (and any other ending)."""
    others = {k: v for k, v in outcomes.items() if k not in ("success", COLLISION, "time limit")}
    return (
        f"| {run} | {name} | {outcomes['success']} / {sum(outcomes.values())} | {outcomes[COLLISION]} | "
        f"{outcomes['time limit']}{f' (other: {others})' if others else ''} |"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished cartpole/tether run directories")
    parser.add_argument("--tasks", type=int, default=30, help="held-out tasks per controller seed")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="controller seeds per run")
    parser.add_argument("--settings", type=setting, nargs="+", default=[{}], metavar="SETTING", help="cost settings to compare")
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]
    tasks = held_out_tasks(args.tasks)

    lines = [
        f"Finished controllers on {args.tasks} held-out tasks (task seed {HELD_OUT_TASK_SEED}, reset seeds "
        f"{HELD_OUT_RESET_SEED}+i), controller seeds {', '.join(map(str, args.seeds))}, at each run's β_max.",
        "",
        "| run | setting | success | tether collisions | time limits |",
        "|---|---|---:|---:|---:|",
    ]
    totals: dict[str, Counter[str]] = {}
    for path in args.runs:
        run = FinishedRun(path)
        if run.config.env != "tether":
            raise SystemExit(f"{path} is a {run.config.model}/{run.config.env} run: this benchmark is for the tether env")
        beta = float(run.summary["beta_max"])
        max_steps = run.config.max_steps
        for knobs in args.settings:
            outcomes: Counter[str] = Counter()
            env = run.pairing.env.factory()
            try:
                for seed in args.seeds:
                    controller = run.controller(seed)
                    if knobs:
                        controller.cost_spec = dataclasses.replace(controller.cost_spec, factory=functools.partial(cost_with, knobs))
                    for i, task in enumerate(tasks):
                        result = controller.rollout(env, task, HELD_OUT_RESET_SEED + i, beta, max_steps or env.max_steps)
                        outcomes[result.failure_reason or "success"] += 1
            finally:
                env.close()
            name = ", ".join(f"{k}={v:g}" for k, v in knobs.items()) or "registered"
            print(f"{path} {name}: {dict(outcomes)}", flush=True)
            lines.append(row(f"`{path.parent.name}/{path.name}`", name, outcomes))
            totals.setdefault(name, Counter()).update(outcomes)
    if len(args.runs) > 1:
        lines += [row("**all**", name, outcomes) for name, outcomes in totals.items()]
    publish("Cost settings on held-out tasks", lines, "results/tether.md", load, args.write)


if __name__ == "__main__":
    main()
