"""Where a trained ensemble's validation error comes from: RMSE per band of one label, and by confidence.

Reads an ``lvspc train`` output directory (``ensemble.pt``, ``perception.json`` and the dataset it was
trained on), re-evaluates the ensemble on the same validation trajectories, and reports:

* RMSE of every label, and the ensemble's mean σ, per band of ``--band-label`` (default: the mass height,
  where the cart-pole's frames are ambiguous);
* RMSE over the fraction of frames the ensemble is most confident about, ranked by the norm of its σ
  (a risk-coverage curve: does σ flag the frames that carry the error?);
* the share of the squared error carried by the worst 1% of frames.

Usage::

    ./dev python benchmarks/perception_error_bands.py TRAIN_DIR [--write]

``--write`` replaces the "Where the validation error comes from" section of docs/perception.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _report import publish  # noqa: E402

from lvspc_core.perception.data import Dataset, validation_trajectories  # noqa: E402
from lvspc_core.perception.ensemble import Normaliser, load_ensemble, read_checkpoint  # noqa: E402
from lvspc_core.perception.training import evaluate  # noqa: E402
from lvspc_core.plugins import load_plugins  # noqa: E402

COVERAGES = (1.0, 0.99, 0.95, 0.9)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("train_dir", type=Path, help="an `lvspc train --out` directory")
    p.add_argument("--model", default="cartpole")
    p.add_argument("--env", default="tether")
    p.add_argument("--band-label", default="p_y_mass")
    p.add_argument("--edges", default="-1.2,-0.6,-0.3,-0.15,-0.05,0.05,0.15,0.5,1.3")
    p.add_argument("--write", action="store_true", help="update docs/perception.md")
    args = p.parse_args(argv)
    load_before = os.getloadavg()[0]

    report = json.loads((args.train_dir / "perception.json").read_text())
    registry = load_plugins()
    pairing = registry.pairing(args.model, args.env)
    dataset = Dataset(Path(report["dataset"]))
    checkpoint = args.train_dir / "ensemble.pt"
    ensemble = load_ensemble(checkpoint, pairing.model, pairing.renderer.image_spec, torch.device("cpu"))
    payload = read_checkpoint(checkpoint)
    normaliser = Normaliser.from_dict(payload["normaliser"])
    val = validation_trajectories(dataset.trajectories, payload["config"]["val_fraction"], int(report["seed"]))
    ev = evaluate(ensemble.loop, dataset, val, normaliser, torch.device("cpu"))
    labels = list(dataset.label_names)
    width = report["pixel_size"] * pairing.renderer.image_spec.width if report.get("pixel_size") else None
    err = ev.mean - ev.target
    sigma = np.sqrt(ev.var)

    def rmse(mask: np.ndarray) -> np.ndarray:
        return np.sqrt(np.mean(err[mask] ** 2, axis=0))

    def pct(values: np.ndarray) -> str:
        if width is None:
            return ", ".join(f"{v:.3f}" for v in values)
        return ", ".join(f"{100 * v / width:.1f} %" for v in values)

    unit = "% of the image width" if width is not None else "label units"
    band = ev.target[:, labels.index(args.band_label)]
    edges = [float(e) for e in args.edges.split(",")]
    beta = payload["config"].get("nll_beta", 0.0)
    lines = [
        f"Ensemble: `{checkpoint}` ({payload['architecture']['members']} members, "
        f"{f'β-NLL, β = {beta:g}' if beta else 'plain NLL'}, {payload['training']['epochs']} epochs).",
        "",
        f"Validation frames: {len(err)}. RMSE per band of `{args.band_label}` ({unit}), and the ensemble's mean σ "
        "in the same unit:",
        "",
        f"| `{args.band_label}` | frames | share | RMSE [{', '.join(labels)}] | mean σ [{', '.join(labels)}] |",
        "|---|---:|---:|---|---|",
    ]
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        mask = (band >= lo) & (band < hi)
        if mask.any():
            lines.append(
                f"| [{lo:g}, {hi:g}) | {mask.sum()} | {mask.mean():.1%} | {pct(rmse(mask))} | {pct(sigma[mask].mean(0))} |"
            )
    confidence = np.linalg.norm(sigma, axis=1)
    lines += ["", f"RMSE over the most confident frames (ranked by ‖σ‖), {unit}:", "",
              f"| coverage | RMSE [{', '.join(labels)}] |", "|---:|---|"]
    for cover in COVERAGES:
        mask = confidence <= np.quantile(confidence, cover)
        lines.append(f"| {cover:.0%} | {pct(rmse(mask))} |")
    worst = []
    for j in range(len(labels)):
        sq = np.sort(err[:, j] ** 2)[::-1]
        worst.append(sq[: max(1, len(sq) // 100)].sum() / sq.sum())
    lines += ["", "Share of the squared error in the worst 1% of frames: "
              + ", ".join(f"{name} {share:.0%}" for name, share in zip(labels, worst, strict=True)) + "."]
    publish("Where the validation error comes from", lines, "perception.md", load_before, args.write)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
