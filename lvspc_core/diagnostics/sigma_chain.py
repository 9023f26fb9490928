"""Where does LVSPC's chain break? σʸ, then the GP's σᶻ, on the decisions before and on each env event, from D.

The chain: where the complex system stops looking like the simple model, the ensemble should be less sure (σʸ
up: link 1), the GP fitted on those frames should give a larger σᶻ at the states and controls that lead there
(link 2), and the cost should price that σᶻ (which entries, in what units: H1). This study needs no MPPI: it
replays each run's training episodes D in the env (lvspc_core/diagnostics/_replay.py) for the env's own events,
runs the run's filter over D for the states (y = μʸ), and reports per label the median of each measure on the
labelled decisions and on the others, with the AUC (0.5: no sign; 1: every labelled decision above every other)
and, with ``--against LABEL``, the AUC against that label's decisions alone (``before:tether_collision`` against
``before:goal_reached``: does σ tell an approach that ends in a touch from one that ends at the goal?):

* ``‖σʸ‖``: the ensemble's, as stored in D, and with ``--ensemble CHECKPOINT`` another ensemble's on the
  replayed frames (the run's own checkpoint reproduces the stored σʸ);
* ``‖σᶻ‖ priced``: the one-step σᶻ over the entries the cost prices (``sigma_entries``; all when it names none);
* ``‖σᶻ‖ observed``: over the entries the ensemble observes (y = C z, the first m);
* ``‖σᶻ/σ₀‖ priced``: each entry over the GP's prior σ for it, so entries in m, m/s and rad/s weigh alike.

Per GP it also gives the share of the priced ‖σᶻ‖² in the unobserved entries, and per *before* label the β the
contrast would need (H3): ``β* = fraction · median task cost per step / Δσ``, Δσ the priced norm's median on the
label minus off it. ``--refit`` fits another GP on the same D, at the run's final ρ, with GPConfig overrides
(``--refit objective=elbo``), and measures it at the same states: two objectives compared on the same data.

    lvspc diagnose sigma_chain RUN_DIR [RUN_DIR ...] [--before 5] [--flag slack=tether_extension<0.97] \\
        [--against before:goal_reached] [--refit objective=elbo ...] [--ensemble CHECKPOINT]
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lvspc_core.diagnostics._replay import parse_flag
from lvspc_core.diagnostics.events import auc

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.config import GPConfig
    from lvspc_core.diagnostics._load import FinishedRun
    from lvspc_core.learning.gp import TransitionGP

DESCRIPTION = "replay runs' episodes D in the env; σʸ and the GP's σᶻ (priced, observed, normalised) before and on each event (AUC), and the β the contrast needs"

PRICED, OBSERVED, NORMALISED = "‖σᶻ‖ priced", "‖σᶻ‖ observed", "‖σᶻ/σ₀‖ priced"


@dataclass(frozen=True)
class GPSigma:
    """One GP's one-step σᶻ ``[N, n]`` at a run's decisions, and its prior σ per entry ``[n]``."""

    label: str
    sigma: np.ndarray
    prior: np.ndarray

    def measures(self, priced: Sequence[int], observed: Sequence[int]) -> dict[str, np.ndarray]:
        """Per decision, each σᶻ measure of the module docstring."""
        p, o = list(priced), list(observed)
        return {
            PRICED: np.linalg.norm(self.sigma[:, p], axis=-1),
            OBSERVED: np.linalg.norm(self.sigma[:, o], axis=-1),
            NORMALISED: np.linalg.norm(self.sigma[:, p] / self.prior[p], axis=-1),
        }

    def unobserved_share(self, priced: Sequence[int], observed: Sequence[int]) -> float:
        """Median over decisions of the share of the priced ‖σᶻ‖² in priced entries the ensemble does not observe."""
        p = list(priced)
        hidden = [i for i in p if i not in set(observed)]
        total = np.square(self.sigma[:, p]).sum(-1)
        return float(np.median(np.square(self.sigma[:, hidden]).sum(-1) / total)) if hidden else 0.0


def beta_needed(on: np.ndarray, off: np.ndarray, task_cost: np.ndarray, fraction: float) -> tuple[float, float]:
    """``(Δσ, β*)``: the median contrast and the β at which it is worth ``fraction`` of the median task cost per
    step (inf when the contrast is not positive: no β makes σᶻ mark the label)."""
    delta = float(np.median(on) - np.median(off))
    return delta, (fraction * float(np.median(task_cost)) / delta if delta > 0 else float("inf"))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders")
    parser.add_argument("--before", type=int, default=5, metavar="H", help="label the last H decisions before each event (default: 5)")
    parser.add_argument("--flag", type=parse_flag, action="append", default=[], metavar="NAME=KEY<VALUE",
                        help="also label the frames where a numeric info entry crosses a threshold (repeatable)")
    parser.add_argument("--against", metavar="LABEL", help="also compare each label with this label's decisions, e.g. before:goal_reached")
    parser.add_argument("--refit", type=_overrides, action="append", default=[], metavar="KEY=VALUE[,KEY=VALUE]",
                        help="also fit a GP on the same D with these GPConfig overrides, e.g. objective=elbo (repeatable)")
    parser.add_argument("--ensemble", type=Path, metavar="CHECKPOINT", help="also σʸ of this perception ensemble on the replayed frames")
    parser.add_argument("--fit-seed", type=int, default=0, help="seed of every --refit (default: 0)")
    parser.add_argument("--fraction", type=float, default=0.1, help="H3's rule: the share of the task cost the σ contrast should be worth (default: 0.1)")


def _overrides(text: str) -> dict[str, Any]:
    """``objective=elbo,iterations=300`` → a dict of GPConfig overrides (values read as JSON where they parse)."""
    out: dict[str, Any] = {}
    for item in text.split(","):
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise argparse.ArgumentTypeError(f"--refit {text!r}: give KEY=VALUE pairs of GPConfig, e.g. objective=elbo")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value.strip()
    return out


def refit_config(base: GPConfig, overrides: dict[str, Any]) -> GPConfig:
    """The run's GPConfig with the overrides, validated like a run's; ValueError naming the bad key."""
    from pydantic import ValidationError

    from lvspc_core.config import GPConfig

    try:
        return GPConfig.model_validate({**base.model_dump(), **overrides})
    except ValidationError as exc:
        problem = exc.errors()[0]
        raise ValueError(f"--refit {overrides}: {'.'.join(map(str, problem['loc']))}: {problem['msg']}") from None


def _sigma_of(gp: TransitionGP, label: str, z: np.ndarray, u: np.ndarray) -> GPSigma:
    import torch

    with torch.no_grad():
        var = gp.variance(torch.as_tensor(z), torch.as_tensor(u)).clamp_min(0)
        return GPSigma(label, var.sqrt().numpy(), gp.prior_variance().sqrt().numpy())


def perceive(run: FinishedRun, checkpoint: Path, replayed: Sequence[Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(μʸ, σʸ²)`` ``[N, m]`` of the ensemble at ``checkpoint`` on the frame each decision read."""
    import torch

    from lvspc_core.perception.ensemble import load_ensemble

    if not checkpoint.exists():
        raise ValueError(f"--ensemble {checkpoint}: no such file; give a checkpoint written by `lvspc train`")
    ensemble = load_ensemble(checkpoint, run.pairing.model, run.pairing.renderer.image_spec, torch.device("cpu"))
    frames = np.stack([o for e in replayed for o in e.observations[:-1]]).astype(np.float32)
    outputs = [ensemble.predict(torch.as_tensor(chunk)) for chunk in np.array_split(frames, max(1, len(frames) // 256))]
    return torch.cat([mu for mu, _ in outputs]).numpy(), torch.cat([var for _, var in outputs]).numpy()


def _task_cost(run: FinishedRun, tasks: list[dict[str, Any]], z: np.ndarray, u: np.ndarray, lengths: list[int]) -> np.ndarray:
    """The task terms (β = 0) at each decision's filter state, summed per step, each episode under its own task."""
    import torch

    from lvspc_core.control.cost import UNCERTAINTY, build_cost

    out, start = [], 0
    for task, length in zip(tasks, lengths):
        zs = torch.as_tensor(z[start : start + length], dtype=torch.float32)[None]
        us = torch.as_tensor(u[start : start + length], dtype=torch.float32)[None]
        terms = build_cost(run.pairing.cost, task, "cpu", torch.float32).terms(zs, torch.zeros_like(zs), us, 0.0)
        out.append(sum(v for k, v in terms.items() if k != UNCERTAINTY)[0].numpy())
        start += length
    return np.concatenate(out)


def study(run: FinishedRun, args: argparse.Namespace) -> list[str]:
    """The report of one run: labels, the σ table, the unobserved share and β* per GP."""
    import torch

    from lvspc_core.diagnostics._replay import labels, replay
    from lvspc_core.diagnostics.regional_sigma import visited_states
    from lvspc_core.learning.gp import TransitionGP
    from lvspc_core.contracts.protocol import episode_seed
    data = run.data()
    seeds = [episode_seed(run.config.seed, k) for k in range(1, len(data) + 1)]
    replayed = replay(run.pairing.env.factory, data, seeds, run.max_steps)
    flags = labels(replayed, args.before, args.flag)
    model = run.pairing.model
    controller = run.controller(run.config.seed)
    z, u = visited_states(controller, data)
    gps: list[GPSigma] = []
    if controller.gp is not None:
        gps.append(_sigma_of(controller.gp, f"{run.config.gp.objective} (the run's)", z, u))
    for overrides in args.refit:
        cfg = refit_config(run.config.gp, overrides)
        gp = TransitionGP.create(model.state_dim, model.control_dim, cfg, free_mean=controller.variant.free_mean, device="cpu", dtype=torch.float32)
        gp.fit(data, controller.dynamics(), controller.settings.filter, model.unobserved_initial_std, torch.Generator().manual_seed(args.fit_seed))
        gps.append(_sigma_of(gp, "refit " + ",".join(f"{k}={v}" for k, v in overrides.items()), z, u))
    tasks = [e.infos[0]["task"] for e in replayed]
    task_cost = _task_cost(run, tasks, z, u, [len(t) for t in data])
    priced = run.priced_entries
    observed = tuple(range(model.observation_dim))
    sigma_y = np.concatenate([np.linalg.norm(t.sigma_y, axis=-1) for t in data])
    sources = [("‖σʸ‖", "the ensemble", sigma_y)]
    if args.ensemble is not None:
        sources.append(("‖σʸ‖", str(args.ensemble), np.linalg.norm(np.sqrt(perceive(run, args.ensemble, replayed)[1]), axis=-1)))
    counts = ", ".join(f"{name} {int(flag.sum())}" for name, flag in flags.items() if flag.any())
    if args.against is not None and args.against not in flags:
        raise ValueError(f"--against {args.against!r} is no label of this run; its labels are {', '.join(flags)}")
    versus = flags.get(args.against) if args.against else None
    lines = [f"### {run.label}: {len(data)} episodes, {sigma_y.size} decisions ({counts})", "",
             "| label | measure | σ of | on it: median | others: median | AUC |" + (f" AUC vs `{args.against}` |" if versus is not None else ""),
             "|---|---|---|---:|---:|---:|" + ("---:|" if versus is not None else "")]
    rows = sources + [(m, g.label, v) for g in gps for m, v in g.measures(priced, observed).items()]
    for name, flag in flags.items():
        if not flag.any() or flag.all():
            continue
        for measure, source, values in rows:
            on, off = values[flag], values[~flag]
            cell = f"| {name} | {measure} | {source} | {np.median(on):.4g} | {np.median(off):.4g} | {auc(on, off):.2f} |"
            if versus is not None:
                cell += f" {auc(on, values[versus & ~flag]):.2f} |"
            lines.append(cell)
    names = ", ".join(model.state_names[i] for i in priced)
    for g in gps:
        lines += ["", f"- {g.label}: the unobserved entries hold {g.unobserved_share(priced, observed):.0%} of the priced ‖σᶻ‖² "
                  f"(median); median σᶻ per entry ({names}): {', '.join(f'{s:.3g}' for s in np.median(g.sigma[:, list(priced)], axis=0))}; "
                  f"prior σ: {', '.join(f'{s:.3g}' for s in g.prior[list(priced)])}"]
        values = g.measures(priced, observed)[PRICED]
        for name, flag in flags.items():
            if name.startswith("before:") and flag.any() and not flag.all():
                delta, beta = beta_needed(values[flag], values[~flag], task_cost, args.fraction)
                lines.append(f"  - {name}: Δσ = {delta:.4g}, worth {run.beta_max * delta:.3g} per step at β = {run.beta_max:g} against a median task "
                             f"cost of {np.median(task_cost):.3g}; β* for {args.fraction:.0%} of it: {beta:.3g}")
    return lines


def run(args: argparse.Namespace) -> int:
    import torch

    from lvspc_core.diagnostics._load import each_run

    torch.set_num_threads(1)  # small ops: one thread is the fastest (docs/performance.md)
    for _, lines in each_run(args.runs, lambda run: study(run, args)):
        print("\n".join(lines) + "\n", flush=True)
    return 0
