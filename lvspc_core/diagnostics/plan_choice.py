"""Does β·σᶻ change what MPPI chooses before a failure? The same samples priced at β = 0 and at the run's β_max.

The last links of LVSPC's chain: σᶻ enters the plan, and the plan's choice moves away from what leads to the
failure. At each decision of a run's episodes D just before an env event (``before:tether_collision``, from a
replay: lvspc_core/diagnostics/_replay.py), and at as many other decisions drawn at random, this draws one set of
MPPI samples around the actions D executed from there (the executed plan), rolls them out under the run's final
ρ and GP from the filter's state, and prices them with the run's cost twice, at β = 0 and at β_max. A sample
*collides* when its predicted rollout pays the cost's collision term (``--term``). Per decision:

* the share of colliding samples, and MPPI's weight on them at β = 0 and at β_max;
* the total-variation distance between the two weightings, and how far the chosen first action moves;
* the mean uncertainty term (β_max·Σ_t‖σᶻ_t‖) of colliding samples minus that of safe ones, against the same
  gap in the task cost: what β·σᶻ adds to the separation the task terms already make.

    lvspc diagnose plan_choice RUN_DIR [RUN_DIR ...] [--before 5] [--event tether_collision] [--others 20]

:func:`choice` is the measurement itself, for any MPPI and cost.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # pragma: no cover - typing only
    import torch

    from lvspc_core.control.cost import PlanningCost
    from lvspc_core.control.mppi import MPPI
    from lvspc_core.diagnostics._load import FinishedRun

DESCRIPTION = "MPPI's samples at decisions before an env event priced at β = 0 and β_max: weight on colliding samples, action shift, what β·σᶻ adds"


@dataclass(frozen=True)
class Choice:
    """One decision's MPPI samples priced at β = 0 and at β (the same samples)."""

    colliding: float  # share of the samples whose predicted rollout pays the collision term
    weight_zero: float  # MPPI's weight on the colliding samples at β = 0
    weight_beta: float  # ... at β
    total_variation: float  # ½‖w₀ − w_β‖₁
    action_shift: float  # ‖u₀(β) − u₀(0)‖ of the weighted first action
    uncertainty_gap: float  # mean β·Σ_t‖σᶻ_t‖ of colliding samples minus safe ones (NaN unless both exist)
    task_gap: float  # the same for the cost at β = 0


def choice(mppi: MPPI, cost: PlanningCost, z0: torch.Tensor, nominal: torch.Tensor, beta: float, term: str) -> Choice:
    """Sample once around ``nominal [T, k]`` from ``z0 [n]``, price at 0 and ``beta``, compare (see :class:`Choice`)."""
    import torch

    from lvspc_core.control.cost import UNCERTAINTY
    from lvspc_core.contracts.specs import sigma_entries_of

    with torch.inference_mode():
        u = mppi.sample(nominal)
        z, sigma = mppi.rollout(z0, u, with_sigma=True, sigma_entries=sigma_entries_of(cost, int(z0.shape[-1])))
        terms = cost.terms(z, sigma, u, beta)
        if term not in terms:
            raise ValueError(f"the cost has no term {term!r}; its terms are {', '.join(terms)}: pass one with --term")
        hit = terms[term].sum(-1) > 0
        with_beta = cost(z, sigma, u, beta)
        without = cost(z, sigma, u, 0.0)
        temperature = float(mppi.cfg.temperature)
        w0, wb = mppi.weights(without, temperature), mppi.weights(with_beta, temperature)
        uncertainty = terms[UNCERTAINTY].sum(-1)

        def gap(values: torch.Tensor) -> float:
            return float(values[hit].mean() - values[~hit].mean()) if bool(hit.any()) and not bool(hit.all()) else float("nan")

        shift = torch.einsum("s,sc->c", wb - w0, u[:, 0])
        return Choice(
            colliding=float(hit.to(torch.float64).mean()),
            weight_zero=float(w0[hit].sum()),
            weight_beta=float(wb[hit].sum()),
            total_variation=float(0.5 * (w0 - wb).abs().sum()),
            action_shift=float(torch.linalg.vector_norm(shift)),
            uncertainty_gap=gap(uncertainty),
            task_gap=gap(without),
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders with a GP")
    parser.add_argument("--before", type=int, default=5, metavar="H", help="the last H decisions before each event (default: 5)")
    parser.add_argument("--event", default="tether_collision", help="the env event (default: tether_collision)")
    parser.add_argument("--term", default="collision", help="the cost term that marks a colliding sample (default: collision)")
    parser.add_argument("--others", type=int, default=20, help="other decisions drawn at random for comparison (default: 20)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the samples and of the drawn decisions (default: 0)")


def choices(run: FinishedRun, args: argparse.Namespace) -> dict[str, list[Choice]]:
    """Per group (``before:EVENT``, ``others``), one :class:`Choice` per decision."""
    import torch

    from lvspc_core.control.cost import build_cost
    from lvspc_core.control.mppi import MPPI
    from lvspc_core.diagnostics._replay import labels, replay
    from lvspc_core.diagnostics.regional_sigma import visited_states
    from lvspc_core.contracts.protocol import episode_seed

    if not run.has_gp:
        raise ValueError(f"no GP was learned (variant {run.config.variant}); pass a run of a variant with a GP")
    data = run.data()
    seeds = [episode_seed(run.config.seed, k) for k in range(1, len(data) + 1)]
    replayed = replay(run.pairing.env.factory, data, seeds, run.max_steps)
    label = f"before:{args.event}"
    flags = labels(replayed, args.before)
    if label not in flags:
        raise ValueError(f"the env reports no event {args.event!r}; its events are {', '.join(k[7:] for k in flags if k.startswith('before:'))}")
    controller = run.controller(run.config.seed)
    z, _ = visited_states(controller, data)
    model, settings = run.pairing.model, controller.settings
    mppi = MPPI(controller.dynamics(), model.control_lower, model.control_upper, settings.mppi,
                generator=torch.Generator().manual_seed(args.seed), device="cpu", dtype=controller.dtype, transition=controller.gp)
    episode_of = np.concatenate([np.full(len(t), i) for i, t in enumerate(data)])
    step_of = np.concatenate([np.arange(len(t)) for t in data])
    rng = np.random.default_rng(args.seed)
    before = np.flatnonzero(flags[label])
    rest = np.flatnonzero(~flags[label])
    groups = {label: before, "others": np.sort(rng.choice(rest, size=min(args.others, rest.size), replace=False))}
    costs = [build_cost(run.pairing.cost, e.infos[0]["task"], "cpu", controller.dtype) for e in replayed]
    horizon = settings.mppi.horizon
    out: dict[str, list[Choice]] = {}
    for name, index in groups.items():
        out[name] = []
        for i in index:
            executed = torch.as_tensor(data[episode_of[i]].u[step_of[i] : step_of[i] + horizon], dtype=controller.dtype)
            nominal = torch.cat([executed, mppi.default_action.expand(horizon - executed.shape[0], -1)])
            z0 = torch.as_tensor(z[i], dtype=controller.dtype)
            out[name].append(choice(mppi, costs[episode_of[i]], z0, nominal, run.beta_max, args.term))
    return out


def table(label: str, groups: dict[str, list[Choice]]) -> list[str]:
    """One row per group: medians over its decisions (the weights: means)."""
    lines = []
    for name, rows in groups.items():
        if not rows:
            continue
        values = {k: np.array([asdict(r)[k] for r in rows]) for k in asdict(rows[0])}

        def median(key: str) -> str:
            finite = values[key][np.isfinite(values[key])]
            return f"{np.median(finite):.3g}" if finite.size else "–"

        lines.append(
            f"| {label} | {name} | {len(rows)} | {median('colliding')} | {values['weight_zero'].mean():.3f} → {values['weight_beta'].mean():.3f} "
            f"| {median('total_variation')} | {median('action_shift')} | {median('uncertainty_gap')} | {median('task_gap')} |"
        )
    return lines


def run(args: argparse.Namespace) -> int:
    import torch

    from lvspc_core.diagnostics._load import each_run

    torch.set_num_threads(1)  # small ops: one thread is the fastest (docs/performance.md)
    print("| run | decisions | n | colliding share (median) | weight on colliding, β = 0 → β_max (mean) | TV(w₀, w_β) | ‖Δu₀‖ "
          "| β·σ gap, colliding − safe | task-cost gap |\n|---|---|---:|---:|---:|---:|---:|---:|---:|")
    for finished, groups in each_run(args.runs, lambda run: choices(run, args)):
        print("\n".join(table(f"{finished.label} (β = {finished.beta_max:g})", groups)), flush=True)
    return 0
