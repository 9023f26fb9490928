"""What does each learned part do to a finished controller? Its final ρ and its GP, each on and off.

A run learns two things between episode 0 (nominal ρ, no GP) and its last episode: the simple model's
parameters ρ (system identification) and, for the GP variants, the transition GP. When the last evaluation is
below the first, this says which of the two it came from. It restores each run's final controller and
evaluates it on the env's test tasks with the same controller seeds, as

* ``learned``: final ρ and GP (what the run's last evaluation measured, up to the controller seed);
* ``nominal-rho-gp``: the GP, with ρ put back to the model's nominal parameters;
* ``learned-rho``: final ρ, no GP;
* ``gp-filter-only``: final ρ and GP, the GP in the GP-UKF only (MPPI neither sees μ_f nor prices σᶻ);
* ``gp-cost-only``: final ρ and GP, the GP in MPPI only (the filter predicts with the simple model);
* ``nominal``: neither (the controller of episode 0).

The four that keep or drop a GP equal ``learned`` for a run without one and are skipped there. ``nominal`` is
one controller for all runs that share an ensemble and settings, so it is evaluated once per seed and reused.
Evaluations are samples: read the differences against the spread over seeds.

    lvspc diagnose ablation RUN_DIR [RUN_DIR ...] --seeds 0 1 [--settings ...] [--tasks N]
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.diagnostics._load import FinishedRun
    from lvspc_core.algorithm import Controller

DESCRIPTION = "evaluate finished controllers with their learned ρ and GP each switched off (what each part contributes)"

#: The settings: command-line name → the label in the table.
SETTINGS = {
    "learned": "learned",
    "nominal-rho-gp": "nominal ρ + GP",
    "learned-rho": "learned ρ",
    "gp-filter-only": "GP in the filter only",
    "gp-cost-only": "GP in MPPI only",
    "nominal": "nominal",
}
#: Settings that differ from ``learned`` only for runs with a GP.
WITH_GP = ("nominal-rho-gp", "learned-rho", "gp-filter-only", "gp-cost-only")


@dataclass(frozen=True)
class Row:
    """One run under one setting: the success rate per controller seed and the failure reasons, pooled."""

    run: str
    variant: str
    rho: tuple[float, ...]
    last: float
    setting: str
    rates: tuple[float, ...]
    failures: dict[str, int]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="controller seeds (default: 0 1)")
    parser.add_argument("--settings", nargs="+", choices=SETTINGS, default=list(SETTINGS), help="which to evaluate (default: all)")
    parser.add_argument("--tasks", type=int, help="evaluate on the first N test tasks only (default: all)")


def configure(run: FinishedRun, seed: int, setting: str) -> Controller:
    """The finished controller with the parts ``setting`` leaves out put back to episode 0's: ρ to nominal,
    the GP out, or the GP out of MPPI or of the filter (the variant's placement, as ``gp-filter-only`` and
    ``gp-cost-only`` train it)."""
    controller = run.controller(seed)
    if setting in ("nominal-rho-gp", "nominal"):
        controller.rho = controller.model.nominal_parameters.copy()
    if setting in ("learned-rho", "nominal"):
        controller.gp = None
    if setting in ("gp-filter-only", "gp-cost-only"):
        placement = "gp_in_control" if setting == "gp-filter-only" else "gp_in_filter"
        controller.variant = dataclasses.replace(controller.variant, **{placement: False})
    return controller


def ablate(runs: list[FinishedRun], seeds: list[int], settings: list[str], tasks: int | None = None) -> list[Row]:
    """Every run under every setting it has (see the module docstring), evaluated with each seed."""
    from lvspc_core.algorithm import evaluate

    rows = []
    nominal: dict[tuple[str, str, int], dict[str, Any]] = {}  # episode 0's controller, evaluated once per key
    for run in runs:
        for setting in [s for s in settings if run.has_gp or s not in WITH_GP]:
            rates, reasons = [], Counter[str]()
            for seed in seeds:
                shared = run.config.model_copy(update={"variant": "no-gp", "seed": 0}).model_dump_json()
                key = (run.summary["perception_checkpoint"], shared, seed)  # what episode 0's controller depends on
                result = nominal.get(key) if setting == "nominal" else None
                if result is None:
                    env = run.pairing.env.factory()
                    try:
                        controller = configure(run, seed, setting)
                        result = evaluate(controller, env, env.test_tasks()[:tasks], run.beta_max, run.max_steps)
                    finally:
                        env.close()
                    if setting == "nominal":
                        nominal[key] = result
                rates.append(result["success_rate"])
                reasons.update(t["failure_reason"] for t in result["tasks"] if not t["success"])
                print(f"{run.label} {SETTINGS[setting]} seed {seed}: {result['success_rate']:.0%}", flush=True)
            rows.append(
                Row(
                    run=run.label,
                    variant=run.config.variant,
                    rho=tuple(float(v) for v in run.state["controller"]["rho"]),
                    last=float(run.summary["evaluations"][-1]["success_rate"]),
                    setting=setting,
                    rates=tuple(rates),
                    failures=dict(sorted(reasons.items())),
                )
            )
    return rows


def table(rows: list[Row]) -> list[str]:
    """The markdown table, and the mean success per (variant, setting) over runs and seeds."""
    lines = [
        "| run | final ρ | last | setting | success per seed | mean | failures |",
        "|---|---|---:|---|---|---:|---|",
    ]
    for r in rows:
        failures = ", ".join(f"{k} {v}" for k, v in r.failures.items()) or "—"
        lines.append(
            f"| `{r.run}` | {', '.join(f'{v:.2f}' for v in r.rho)} | {r.last:.1f} | {SETTINGS[r.setting]} | "
            f"{', '.join(f'{v:.1f}' for v in r.rates)} | {statistics.mean(r.rates):.2f} | {failures} |"
        )
    pooled: dict[tuple[str, str], list[float]] = {}
    for r in rows:
        pooled.setdefault((r.variant, r.setting), []).extend(r.rates)
    means = [f"`{variant}` {SETTINGS[setting]} {statistics.mean(rates):.2f} ({len(rates)})" for (variant, setting), rates in pooled.items()]
    return [*lines, "", "Mean success over runs and seeds: " + "; ".join(means) + "."]


def run(args: argparse.Namespace) -> int:
    import torch

    from lvspc_core.diagnostics._load import load_run

    torch.set_num_threads(1)  # small ops: one thread is the fastest (docs/performance.md)
    runs = [load_run(path) for path in args.runs]
    model = runs[0].pairing.model
    print(
        f"Final controllers on the test tasks, controller seeds {', '.join(map(str, args.seeds))}, at each run's β_max; "
        f"ρ = ({', '.join(p.name for p in model.parameters)}), nominal "
        f"({', '.join(f'{v:g}' for v in model.nominal_parameters)}); `last` = the run's own last evaluation.\n"
    )
    print("\n".join(table(ablate(runs, args.seeds, args.settings, args.tasks))))
    return 0
