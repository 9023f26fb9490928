"""Does a slack start make the rope task harder for the rigid-link controller? Finished controllers on slacker test starts.

The paper's rope starts slack and its robot "pulls it taut to keep the approximation more accurate" (Fig. 1);
its rigid-link-only controller fails by snagging in about half the episodes. The env's starts are nearly
taut (93–99 % of the rope's length apart), and there ``no-gp`` already succeeds in ~0.86. This evaluates
finished rigid_link/rope controllers on the env's 10 test starts drawn with other gripper distances
(``RopeEnv(taut=...)``: the same seeded centres and skews, only the distance differs), with the run's β_max
and the controller seeds given, and reports the success, the failures, how many steps the successes took,
and how often the rope touched a protrusion (the env's ``snagged`` event, per step).

    ./dev python benchmarks/rope_slack_starts.py RUN_DIR [RUN_DIR ...] --seeds 0 1 2 --taut 0.93-0.99 0.8-0.9 [--write]

``--write`` records the section "Slack starts" in docs/results/rope.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
from collections import Counter
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402
from _runs import FinishedRun  # noqa: E402

from lvspc_core.runner import evaluate  # noqa: E402
from lvspc_rope import layout  # noqa: E402
from lvspc_rope.env import RopeEnv  # noqa: E402


def taut_range(text: str) -> tuple[float, float]:
    """``LOW-HIGH`` (fractions of the rope's length) → (LOW, HIGH)."""
    try:
        low, high = (float(v) for v in text.split("-"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: give the range as LOW-HIGH, e.g. 0.8-0.9") from None
    return low, high


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished rigid_link/rope run directories")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="controller seeds")
    parser.add_argument(
        "--taut", type=taut_range, nargs="+", default=[layout.TAUT_RANGE, (0.8, 0.9)],
        help="start gripper distances as LOW-HIGH fractions of the rope's length (default: the env's, and 0.8-0.9)",
    )
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/rope.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    lines = [
        f"Finished controllers on the env's 10 test starts drawn at each gripper distance (fraction of the "
        f"{layout.ROPE_LENGTH} m rope), controller seeds {', '.join(map(str, args.seeds))}, at each run's β_max; "
        "`snagged` is the fraction of steps with the rope on a protrusion.",
        "",
        "| run | start gripper distance | success per seed | success | failures | median steps of successes | snagged | episodes with a snag |",
        "|---|---|---|---:|---|---:|---:|---:|",
    ]
    for path in args.runs:
        run = FinishedRun(path)
        if run.config.env not in ("rope", "rope128"):
            raise SystemExit(f"{path} is a {run.config.model}/{run.config.env} run: this benchmark is for the rope env")
        beta = float(run.summary["beta_max"])
        max_steps = run.config.max_steps or run.pairing.env.max_steps
        for taut in args.taut:
            env = RopeEnv(run.pairing.env.image_spec.height, taut=taut)
            tasks = env.test_tasks()
            rates, outcomes = [], []
            try:
                for seed in args.seeds:
                    result = evaluate(run.controller(seed), env, tasks, beta, max_steps)
                    rates.append(result["success_rate"])
                    outcomes += result["tasks"]
                    print(f"{path} taut {taut[0]:g}-{taut[1]:g} seed {seed}: {rates[-1]:.0%}", flush=True)
            finally:
                env.close()
            failures = Counter(o["failure_reason"] for o in outcomes if not o["success"])
            steps = [o["steps"] for o in outcomes if o["success"]]
            snags = [o["events"].get("snagged", 0) for o in outcomes]
            lines.append(
                f"| `{path.parent.name}/{path.name}` | {taut[0]:g}–{taut[1]:g} | {', '.join(f'{r:.1f}' for r in rates)} | "
                f"{len(steps)} / {len(outcomes)} | {', '.join(f'{k} {v}' for k, v in sorted(failures.items())) or '—'} | "
                f"{statistics.median(steps) if steps else float('nan'):.0f} | "
                f"{sum(snags) / max(1, sum(o['steps'] for o in outcomes)):.2f} | {sum(n > 0 for n in snags)} / {len(outcomes)} |"
            )
    publish("Slack starts", lines, "results/rope.md", load, args.write)


if __name__ == "__main__":
    main()
