"""Where does the learned GP say the simple model is wrong? Its one-step σᶻ over a plane of the state space.

The GP's σᶻ is the part of LVSPC that should steer MPPI away from where the simple model fails. This evaluates
a finished run's GP on a grid over two state entries (``--x``, ``--y``; the others fixed by ``--at``, default
0, the control by ``--u``) and draws ‖σᶻ‖ of the observed entries (the positions y = z[:m], what a cost such as
the tether's reads) beside ‖σᶻ‖ of the unobserved ones (velocities), with an optional box (``--box``, e.g. the
band where an env applies a force the model lacks) and the median of each inside and outside the box.

    lvspc diagnose sigma_map RUN_DIR --x p_x_mass --y p_y_mass --at p_x_cart=@x --box -0.35,0.15,-1.1,-0.75

``--at NAME=@x`` (or ``@y``) ties an entry to the grid's x (or y) value, e.g. the cart under the mass.
"""

from __future__ import annotations

import argparse
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from lvspc_core.contracts.safe_io import atomic_write_bytes

DESCRIPTION = "the run's GP σᶻ over a plane of two state entries (observed vs unobserved entries), with a box drawn"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("runs", type=Path, nargs="+", metavar="RUN_DIR", help="finished run folders with a GP")
    parser.add_argument("--x", required=True, help="state entry on the horizontal axis (a name of the model's state)")
    parser.add_argument("--y", required=True, help="state entry on the vertical axis")
    parser.add_argument("--xlim", type=_pair, default=(-1.5, 1.5), metavar="LO,HI", help="grid range of --x (default -1.5,1.5)")
    parser.add_argument("--ylim", type=_pair, default=(-1.5, 0.0), metavar="LO,HI", help="grid range of --y (default -1.5,0)")
    parser.add_argument("--at", nargs="*", default=[], metavar="NAME=VALUE", help="the other entries (default 0); VALUE may be @x or @y")
    parser.add_argument("--u", type=float, nargs="*", default=None, help="the control (default: zeros)")
    parser.add_argument("--box", type=_box, metavar="X0,X1,Y0,Y1", help="a rectangle to draw and to compare inside against outside")
    parser.add_argument("--grid", type=int, default=61, help="grid points per axis (default 61)")
    parser.add_argument("--out", type=Path, help="the figure (default: RUN_DIR/sigma-map.png of the first run)")


def _pair(text: str) -> tuple[float, float]:
    lo, hi = (float(v) for v in text.split(","))
    return lo, hi


def _box(text: str) -> tuple[float, float, float, float]:
    values = tuple(float(v) for v in text.split(","))
    if len(values) != 4:
        raise argparse.ArgumentTypeError(f"--box {text!r}: give X0,X1,Y0,Y1")
    return values  # type: ignore[return-value]


@dataclass(frozen=True)
class SigmaMap:
    """‖σᶻ‖ of the observed and of the unobserved entries on a grid ``[len(ys), len(xs)]``."""

    xs: np.ndarray
    ys: np.ndarray
    observed: np.ndarray
    unobserved: np.ndarray

    def inside(self, box: tuple[float, float, float, float]) -> np.ndarray:
        gx, gy = np.meshgrid(self.xs, self.ys)
        return (gx >= box[0]) & (gx <= box[1]) & (gy >= box[2]) & (gy <= box[3])


def sigma_map(gp: object, state_names: tuple[str, ...], observation_dim: int, control_dim: int, x: str, y: str,
              xlim: tuple[float, float], ylim: tuple[float, float], at: dict[str, str], u: list[float] | None, grid: int) -> SigmaMap:
    """Evaluate ``gp.variance`` (a :class:`~lvspc_core.contracts.specs.TransitionModel`) on the grid."""
    import torch

    names = list(state_names)
    for name in (x, y, *at):
        if name not in names:
            raise ValueError(f"no state entry {name!r}; the model's state is {', '.join(names)}")
    xs, ys = np.linspace(*xlim, grid), np.linspace(*ylim, grid)
    gx, gy = np.meshgrid(xs, ys)
    z = np.zeros((gx.size, len(names)))
    z[:, names.index(x)], z[:, names.index(y)] = gx.ravel(), gy.ravel()
    for name, value in at.items():
        z[:, names.index(name)] = {"@x": gx.ravel(), "@y": gy.ravel()}.get(value, float(value) if value not in ("@x", "@y") else 0.0)
    controls = np.tile(np.asarray(u if u is not None else [0.0] * control_dim, dtype=np.float64), (z.shape[0], 1))
    with torch.no_grad():
        var = gp.variance(torch.as_tensor(z, dtype=torch.float32), torch.as_tensor(controls, dtype=torch.float32))  # type: ignore[attr-defined]
    sigma = var.clamp_min(0).sqrt().numpy().reshape(grid, grid, len(names))
    norm = lambda s: np.linalg.norm(s, axis=-1)  # noqa: E731
    return SigmaMap(xs, ys, norm(sigma[..., :observation_dim]), norm(sigma[..., observation_dim:]))


def run(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from lvspc_core.diagnostics._load import RunLoadError, load_run

    at = dict(item.split("=", 1) for item in args.at)
    finished = [load_run(path) for path in args.runs]
    without = [r.path for r in finished if not r.has_gp]
    if without:
        raise RunLoadError(f"{', '.join(map(str, without))}: no GP was learned (variant {finished[0].config.variant}); pass runs of a variant with a GP")
    fig, axes = plt.subplots(len(finished), 2, figsize=(9, 3.6 * len(finished)), squeeze=False)
    print("| run | ‖σ observed‖ inside / outside the box | ‖σ unobserved‖ inside / outside |\n|---|---|---|")
    for row, r in zip(axes, finished):
        model = r.pairing.model
        m = sigma_map(r.controller(0).gp, model.state_names, model.observation_dim, model.control_dim, args.x, args.y,
                      args.xlim, args.ylim, at, args.u, args.grid)
        for ax, values, what in ((row[0], m.observed, "observed entries"), (row[1], m.unobserved, "unobserved entries")):
            image = ax.pcolormesh(m.xs, m.ys, values, shading="auto", cmap="viridis")
            fig.colorbar(image, ax=ax, label="‖σᶻ‖ (one step)")
            ax.set(xlabel=args.x, ylabel=args.y, title=f"{r.label}: {what}", aspect="equal")
            if args.box:
                x0, x1, y0, y1 = args.box
                ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="red", linewidth=1.5))
        if args.box:
            inside = m.inside(args.box)
            cells = [f"{np.median(v[inside]):.3g} / {np.median(v[~inside]):.3g}" for v in (m.observed, m.unobserved)]
            print(f"| {r.label} | {cells[0]} | {cells[1]} |")
    fig.tight_layout()
    out = args.out or finished[0].path / "sigma-map.png"
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=110)
    plt.close(fig)
    atomic_write_bytes(Path(out), buffer.getvalue())
    print(f"figure: {out}")
    return 0
