"""Is the GP's σᶻ higher where the simple model is wrong? Per state entry, inside a region against outside.

A zero-mean GP can say *where* the simple model fails only through σᶻ, so the method's defining property is a
contrast: σᶻ higher in the region the model gets wrong (an env's gust band, say) than elsewhere, in the entries
the cost prices. This evaluates a finished run's GP at the states of its own episodes D, as the run's filter
estimated them (final ρ and GP, y = μʸ), each with the control taken there, and reports per state entry, and
for ‖σᶻ‖ over the entries the task cost declares (``sigma_entries``), the median inside and outside a box over
named state entries, their ratio, and the AUC (P(σ at a random inside state > σ at a random outside state):
0.5 no sign, 1 every inside state above every outside one).

    lvspc diagnose regional_sigma RUN_DIR --box p_x_mass=-0.35,0.15 p_y_mass=-1.1,-0.75

(the ``cartpole_gusty`` band). :func:`contrast` is the measurement itself, for σ from anywhere.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from lvspc_core.diagnostics.events import auc

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.algorithm import Controller
    from lvspc_core.diagnostics._load import FinishedRun
    from lvspc_core.trajectory import Trajectory

DESCRIPTION = "the run's GP σᶻ per state entry at the states of its episodes, inside a box against outside (ratio, AUC)"

Box = dict[str, tuple[float, float]]


@dataclass(frozen=True)
class Contrast:
    """One σ measure inside a region against outside it."""

    inside_median: float
    outside_median: float
    auc: float

    @property
    def ratio(self) -> float:
        return self.inside_median / self.outside_median


def contrast(inside: np.ndarray, outside: np.ndarray) -> Contrast:
    """The contrast of σ values ``inside[N]`` against ``outside[M]`` (both non-empty)."""
    if inside.size == 0 or outside.size == 0:
        raise ValueError(
            f"need states inside and outside the region (got {inside.size} inside, {outside.size} outside): "
            "choose a region that holds some of the states, not all"
        )
    return Contrast(float(np.median(inside)), float(np.median(outside)), auc(inside, outside))


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders with a GP")
    parser.add_argument("--box", nargs="+", required=True, type=_bound, metavar="NAME=LO,HI",
                        help="the region: each named state entry within [LO, HI]")


def _bound(text: str) -> tuple[str, tuple[float, float]]:
    try:
        name, values = text.split("=", 1)
        lo, hi = (float(v) for v in values.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--box {text!r}: give NAME=LO,HI, e.g. p_x_mass=-0.35,0.15") from None
    if not lo < hi:
        raise argparse.ArgumentTypeError(f"--box {text!r}: LO must be below HI")
    return name, (lo, hi)


def in_box(z: np.ndarray, state_names: tuple[str, ...], box: Box) -> np.ndarray:
    """Bool ``[N]``: the states ``z[N, n]`` whose named entries all lie in the box."""
    unknown = [name for name in box if name not in state_names]
    if unknown:
        raise ValueError(f"--box names {', '.join(unknown)}, not state entries; the model's state is {', '.join(state_names)}")
    inside = np.ones(z.shape[0], dtype=bool)
    for name, (lo, hi) in box.items():
        column = z[:, state_names.index(name)]
        inside &= (column >= lo) & (column <= hi)
    return inside


def visited_states(controller: Controller, data: list[Trajectory]) -> tuple[np.ndarray, np.ndarray]:
    """``(z[N, n], u[N, k])``: the controller's filter mean at every step of the episodes and the control taken."""
    import torch

    from lvspc_core.filtering.gpukf import GPUKF

    model = controller.model
    transition = controller.gp if controller.variant.gp_in_filter else None
    kf = GPUKF(controller.dynamics(), model.observation_dim, controller.settings.filter, transition, state_dim=model.state_dim)
    states, controls = [], []
    with torch.no_grad():
        for traj in data:
            mu = torch.as_tensor(traj.mu_y, dtype=controller.dtype)
            var = torch.as_tensor(traj.var_y, dtype=controller.dtype)
            u = torch.as_tensor(traj.u, dtype=controller.dtype)
            belief = kf.initial_belief(mu[0], var[0], model.unobserved_initial_std)
            states.append(belief.mean)
            for t in range(1, len(traj)):
                belief = kf.step(belief, u[t - 1], mu[t], var[t])
                states.append(belief.mean)
            controls.append(u)
    return torch.stack(states).numpy(), torch.cat(controls).numpy()


def contrasts(run: FinishedRun, box: Box) -> dict[str, Contrast]:
    """Per state entry, and for ``‖σᶻ‖`` over the cost's priced entries, σ inside the box against outside."""
    import torch

    if not run.has_gp:
        raise ValueError(f"no GP was learned (variant {run.config.variant}); pass a run of a variant with a GP")
    model = run.pairing.model
    controller = run.controller(run.config.seed)
    z, u = visited_states(controller, run.data())
    inside = in_box(z, model.state_names, box)
    gp = controller.gp
    assert gp is not None  # has_gp
    with torch.no_grad():
        sigma = gp.variance(torch.as_tensor(z), torch.as_tensor(u)).clamp_min(0).sqrt().numpy()
    priced = run.priced_entries
    out = {name: contrast(sigma[inside, i], sigma[~inside, i]) for i, name in enumerate(model.state_names)}
    norm = np.linalg.norm(sigma[:, list(priced)], axis=-1)
    label = f"‖σᶻ‖ priced ({', '.join(model.state_names[i] for i in priced)})"
    out[label] = contrast(norm[inside], norm[~inside])
    return out


def run(args: argparse.Namespace) -> int:
    import torch

    from lvspc_core.diagnostics._load import each_run

    torch.set_num_threads(1)  # small ops: one thread is the fastest (docs/performance.md)
    box = dict(args.box)
    print("| run | σᶻ of | inside: median | outside: median | ratio | AUC |\n|---|---|---:|---:|---:|---:|")
    for finished, rows in each_run(args.runs, lambda run: contrasts(run, box)):
        for label, c in rows.items():
            print(f"| {finished.label} | {label} | {c.inside_median:.4g} | {c.outside_median:.4g} | {c.ratio:.2f} | {c.auc:.3f} |")
    return 0
