"""Does the uncertainty mark the env's events? ‖σʸ‖ and the plan's ‖σᶻ‖ on the frames where each event fires.

LVSPC rests on a chain: where the complex system stops looking like the simple model (a rope caught on a
protrusion, a slack tether), the ensemble should be less sure (σʸ up), and the GP, fitted on the filter's view
of those frames, should predict a larger σᶻ in the states that lead there, which MPPI's β·σᶻ term avoids. This
says which link holds. It restores each run's final controller, evaluates it on the env's test tasks with the
controller seeds given (at the run's β_max), and pairs every decision with the env's ``events`` of the frame it
read. Per event it reports the decisions on which it fired, the median [p10, p90] of ‖σʸ‖ and of the one-step
‖σᶻ‖ of the optimised plan (runs with a GP) on those decisions and on the others, and the AUC of each for telling
them apart (0.5: no sign; 1: every event frame above every other). Per outcome (success or failure reason) it
counts the episodes in which each event fired, and those in which it fired at the last decision.

    lvspc diagnose events RUN_DIR [RUN_DIR ...] --seeds 0 1 [--tasks N]
"""

from __future__ import annotations

import argparse
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.diagnostics._load import FinishedRun

DESCRIPTION = "evaluate finished controllers; σʸ and the plan's σᶻ on the frames where each env event fires, against the rest"


@dataclass(frozen=True)
class Episode:
    """One evaluated test episode: its outcome, and per decision the events of its frame and the uncertainties."""

    outcome: str  # "success" or the failure reason
    events: list[dict[str, bool]]  # per decision
    sigma_y: np.ndarray  # [T] ‖σʸ‖
    sigma_z: np.ndarray  # [T] one-step ‖σᶻ‖ of the plan (NaN without a GP)
    fired: dict[str, int]  # steps of the whole episode on which each event fired (the runner's count)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders")
    parser.add_argument("--seeds", type=int, nargs="+", default=[0], help="controller seeds (default: 0)")
    parser.add_argument("--tasks", type=int, help="evaluate on the first N test tasks only (default: all)")


def auc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(a random positive > a random negative), ties counting ½ (the Mann–Whitney U statistic over n·m)."""
    if positive.size == 0 or negative.size == 0:
        return float("nan")
    diff = positive[:, None] - negative[None, :]
    return float((diff > 0).mean() + 0.5 * (diff == 0).mean())


def episodes(run: FinishedRun, seed: int, tasks: int | None = None) -> list[Episode]:
    """The run's final controller, seeded ``seed``, on the env's test tasks as ``evaluate`` runs them."""
    from lvspc_core.contracts.protocol import evaluation_seed
    from lvspc_core.diagnostics._load import Observed

    controller = run.controller(seed)
    env = Observed(run.pairing.env.factory())
    out = []
    try:
        for i, task in enumerate(env.test_tasks()[:tasks]):
            result = controller.episode(env, task, evaluation_seed(i), run.beta_max, run.max_steps, record=True)
            frames = result.frames
            out.append(
                Episode(
                    outcome="success" if result.success else str(result.failure_reason),
                    events=[{k: bool(v) for k, v in info.get("events", {}).items()} for info in env.infos[: len(frames)]],
                    sigma_y=np.array([np.linalg.norm(f["sigma_y"]) for f in frames]),
                    sigma_z=np.array([np.linalg.norm(f["plan_sigma"][0]) if run.has_gp else np.nan for f in frames]),
                    fired=dict(result.events),
                )
            )
    finally:
        env.close()
    return out


def _band(values: np.ndarray) -> str:
    return f"{np.median(values):.4f} [{np.percentile(values, 10):.4f}, {np.percentile(values, 90):.4f}]" if values.size else "–"


def table(eps: list[Episode]) -> list[str]:
    """The outcome table and, per event seen on a decision, the uncertainty on its frames against the rest."""
    names = sorted({name for e in eps for name in e.fired} | {name for e in eps for d in e.events for name in d})
    lines = [
        "| outcome | episodes | " + " | ".join(f"with `{n}` / at the last decision" for n in names) + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    for outcome, count in sorted(Counter(e.outcome for e in eps).items()):
        group = [e for e in eps if e.outcome == outcome]
        cells = [
            f"{sum(e.fired.get(n, 0) > 0 for e in group)} / {sum(bool(e.events) and e.events[-1].get(n, False) for e in group)}"
            for n in names
        ]
        lines.append(f"| {outcome} | {count} | " + " | ".join(cells) + " |")
    lines += ["", "| event | decisions on it | measure | on it: median [p10, p90] | others | AUC |", "|---|---:|---|---:|---:|---:|"]
    flags = {n: np.array([d.get(n, False) for e in eps for d in e.events], dtype=bool) for n in names}
    measures = {"‖σʸ‖": np.concatenate([e.sigma_y for e in eps]), "‖σᶻ‖ of the plan": np.concatenate([e.sigma_z for e in eps])}
    for name, flag in flags.items():
        for label, values in measures.items():
            if np.isnan(values).all():
                continue
            on, off = values[flag], values[~flag]
            lines.append(f"| `{name}` | {int(flag.sum())} | {label} | {_band(on)} | {_band(off)} | {auc(on, off):.2f} |")
    return lines


def run(args: argparse.Namespace) -> int:
    import torch

    from lvspc_core.diagnostics._load import load_run

    torch.set_num_threads(1)  # small ops: one thread is the fastest (docs/performance.md)
    eps: list[Episode] = []
    for path in args.runs:
        finished = load_run(path)
        for seed in args.seeds:
            got = episodes(finished, seed, args.tasks)
            print(f"{finished.label} seed {seed}: {sum(e.outcome == 'success' for e in got)} / {len(got)} succeeded", flush=True)
            eps.extend(got)
    decisions = sum(len(e.events) for e in eps)
    print(f"\n{len(eps)} test episodes, {decisions} decisions; controller seeds {', '.join(map(str, args.seeds))}, each run at its β_max.\n")
    print("\n".join(table(eps)))
    return 0
