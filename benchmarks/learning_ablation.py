"""What does each learned part do to a finished controller? Its final ρ and its GP, each on and off.

Between episode 0 (nominal ρ, no GP) and episode 20 a run learns two things: the simple model's parameters ρ
(system identification) and, for the GP variants, the transition GP. When the success at episode 20 is below
the one at episode 0, this says which of the two it came from: it restores finished runs' controllers and
evaluates each on the env's test tasks, with the same controller seeds, as

* ``learned``: final ρ and GP (what the run's last evaluation measured, up to the controller seed);
* ``nominal-rho-gp`` (*nominal ρ + GP*): the GP, with ρ put back to the model's nominal parameters;
* ``learned-rho`` (*learned ρ*): final ρ, no GP;
* ``gp-filter-only`` (*GP in the filter only*): final ρ and GP at β = 0 (its Q enters the GP-UKF, not the cost);
* ``gp-mppi-only`` (*GP in MPPI only*): final ρ and GP with ``filter.online_gp = false`` (only the cost's β·σᶻ);
* ``nominal``: neither (the controller of episode 0).

The four that keep or drop the GP equal ``learned`` for runs without one, and are skipped there. At the run's
β_max unless said (without a GP there is no σᶻ, so β changes nothing). ``nominal`` is one
controller for all runs that share an ensemble and settings: it is evaluated once per seed and reused.
Evaluations are samples (a test task can go either way with another seed): read the differences against the
spread over seeds.

    ./dev python benchmarks/learning_ablation.py RUN_DIR [RUN_DIR ...] --seeds 0 1 [--settings ...] [--write]

``--write`` records the section "What the learned parts do" in docs/results/tether.md.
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

from lvspc_core.runner import Controller, evaluate  # noqa: E402

#: The settings: command-line name → the label in the table.
SETTINGS = {
    "learned": "learned",
    "nominal-rho-gp": "nominal ρ + GP",
    "learned-rho": "learned ρ",
    "gp-filter-only": "GP in the filter only",
    "gp-mppi-only": "GP in MPPI only",
    "nominal": "nominal",
}
#: Settings that differ from ``learned`` only for runs with a GP.
WITH_GP = ("nominal-rho-gp", "learned-rho", "gp-filter-only", "gp-mppi-only")


def configure(run: FinishedRun, seed: int, setting: str) -> tuple[Controller, float]:
    """The finished controller, and the β to evaluate it at, with the parts ``setting`` leaves out put back to
    episode 0's: ρ to nominal, the GP out, or the GP out of the filter (``filter.online_gp``) or of the cost (β)."""
    config = run.config
    if setting == "gp-mppi-only":
        config = config.model_copy(update={"filter": config.filter.model_copy(update={"online_gp": False})})
    controller = run.controller(seed, config)
    if setting in ("nominal-rho-gp", "nominal"):
        controller.rho = controller.model.nominal_parameters.copy()
    if setting in ("learned-rho", "nominal"):
        controller.gp = None
    return controller, 0.0 if setting == "gp-filter-only" else float(run.summary["beta_max"])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="finished run directories")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="controller seeds")
    parser.add_argument(
        "--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS), help="which to evaluate (default: all)"
    )
    parser.add_argument("--write", action="store_true", help="record the section in docs/results/tether.md")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load = os.getloadavg()[0]

    rows = []
    nominal: dict[tuple[str, str, int], dict] = {}  # results of episode 0's controller, evaluated once per key
    for path in args.runs:
        run = FinishedRun(path)
        names = [s for s in args.settings if run.has_gp or s not in WITH_GP]
        for setting in names:
            rates, reasons = [], Counter()
            for seed in args.seeds:
                shared = run.config.model_copy(update={"variant": "no-gp", "seed": 0}).model_dump_json()
                key = (run.summary["perception_checkpoint"], shared, seed)  # what episode 0's controller depends on
                result = nominal.get(key) if setting == "nominal" else None
                if result is None:
                    env = run.pairing.env.factory()
                    try:
                        controller, beta = configure(run, seed, setting)
                        max_steps = run.config.max_steps or run.pairing.env.max_steps
                        result = evaluate(controller, env, env.test_tasks(), beta, max_steps)
                    finally:
                        env.close()
                    if setting == "nominal":
                        nominal[key] = result
                rates.append(result["success_rate"])
                reasons.update(t["failure_reason"] for t in result["tasks"] if not t["success"])
                print(f"{path} {SETTINGS[setting]} seed {seed}: {result['success_rate']:.0%}", flush=True)
            rows.append((path, run, setting, rates, reasons))

    lines = [
        f"Finished runs' controllers on the env's test tasks, controller seeds {', '.join(map(str, args.seeds))}, "
        f"at each run's β_max (β = 0 for *GP in the filter only*); ρ = ({', '.join(p.name for p in rows[0][1].pairing.model.parameters)}), nominal "
        f"({', '.join(f'{v:g}' for v in rows[0][1].pairing.model.nominal_parameters)}); `last` = the run's own "
        "evaluation after its last episode; 1 torch thread.",
        "",
        "| run | final ρ | last | setting | success per seed | mean | failures |",
        "|---|---|---:|---|---|---:|---|",
    ]
    for path, run, setting, rates, reasons in rows:
        rho = ", ".join(f"{v:.2f}" for v in run.state["controller"]["rho"])
        last = run.summary["evaluations"][-1]["success_rate"]
        failures = ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) or "—"
        lines.append(
            f"| `{path.parent.name}/{path.name}` | {rho} | {last:.1f} | {SETTINGS[setting]} | "
            f"{', '.join(f'{r:.1f}' for r in rates)} | {statistics.mean(rates):.2f} | {failures} |"
        )
    pooled: dict[tuple[str, str], list[float]] = {}
    for _path, run, setting, rates, _reasons in rows:
        if setting != "nominal":
            pooled.setdefault((run.config.variant, setting), []).extend(rates)
    means = [
        f"`{variant}` {SETTINGS[setting]} {statistics.mean(rates):.2f} ({len(rates)})" for (variant, setting), rates in pooled.items()
    ]
    if nominal:
        means.append(f"nominal {statistics.mean(r['success_rate'] for r in nominal.values()):.2f} ({len(nominal)} distinct)")
    lines += ["", "Mean success (evaluations) over runs and seeds: " + "; ".join(means) + "."]
    publish("What the learned parts do", lines, "results/tether.md", load, args.write)


if __name__ == "__main__":
    main()
