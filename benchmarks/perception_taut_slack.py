"""Does the ensemble's σʸ flag images that do not look like the simple model? (the claim LVSPC rests on)

Loads a cart-pole ensemble, rolls the tether env with random actions, and splits its frames into *taut*
(pivot–mass distance ≥ 0.97 × tether length: the tether looks like a rigid pole) and *slack* (it does not),
next to the simple model's own validation frames. For each group it reports the mean predicted σʸ per
dimension and the position errors of the mass and the cart, plus how well σ of the mass separates slack from
taut frames (AUROC). Writes the result between the markers in ``docs/perception.md``.

    ./dev python benchmarks/perception_taut_slack.py --checkpoint DIR/ensemble.pt --data DIR/data
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import re
import sys
import time
from pathlib import Path

import numpy as np
import torch

from lvspc_core.perception.data import Dataset, iterate_frames, validation_trajectories
from lvspc_core.perception.ensemble import load_ensemble
from lvspc_core.plugins import load_plugins

ROOT = Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- taut-slack:begin -->", "<!-- taut-slack:end -->"
TAUT = 0.97


def rollout_env(env_name: str, episodes: int, steps: int, seed: int) -> dict[str, np.ndarray]:
    """Env frames under random actions held for 1–6 steps (long pushes swing the mass up and slacken the tether)."""
    registry = load_plugins()
    env = registry.env(env_name).factory()
    rng = np.random.default_rng(seed)
    images, cart, mass, extension = [], [], [], []
    try:
        for ep in range(episodes):
            obs, info = env.reset(seed=seed * 1000 + ep)
            action, hold = np.zeros(len(env.action_low)), 0
            for _ in range(steps):
                images.append(obs)
                cart.append(info["cart_position"][0])
                mass.append(info["mass_position"])
                extension.append(info["tether_extension"])
                if hold == 0:
                    action = rng.uniform(env.action_low, env.action_high)
                    hold = int(rng.integers(1, 7))
                hold -= 1
                obs, _, terminated, truncated, info = env.step(action)
                if terminated or truncated:
                    break
    finally:
        env.close()
    return {
        "images": np.stack(images).astype(np.float32),
        "cart": np.asarray(cart),
        "mass": np.stack(mass),
        "extension": np.asarray(extension),
    }


def predict(ensemble, images: np.ndarray, batch: int = 512) -> tuple[np.ndarray, np.ndarray]:
    means, variances = [], []
    for b in range(0, len(images), batch):
        mu, var = ensemble.predict(torch.from_numpy(images[b : b + batch]))
        means.append(mu.cpu().numpy())
        variances.append(var.cpu().numpy())
    return np.concatenate(means), np.concatenate(variances)


def auroc(positive: np.ndarray, negative: np.ndarray) -> float:
    """P(score of a random positive > score of a random negative), ties counting ½ (Mann–Whitney U)."""
    scores = np.concatenate([positive, negative])
    order = scores.argsort(kind="mergesort")
    ranks = np.empty(len(scores))
    ranks[order] = np.arange(1, len(scores) + 1)
    for value in np.unique(scores):  # average ranks of ties
        tie = scores == value
        ranks[tie] = ranks[tie].mean()
    u = ranks[: len(positive)].sum() - len(positive) * (len(positive) + 1) / 2
    return float(u / (len(positive) * len(negative)))


def summarise(name: str, mu: np.ndarray, var: np.ndarray, y: np.ndarray) -> dict[str, float | str | int]:
    sigma = np.sqrt(var)
    mass_err = np.linalg.norm(mu[:, 1:3] - y[:, 1:3], axis=1)
    return {
        "group": name,
        "frames": int(len(mu)),
        "sigma_cart": float(sigma[:, 0].mean()),
        "sigma_mass_x": float(sigma[:, 1].mean()),
        "sigma_mass_y": float(sigma[:, 2].mean()),
        "mass_error_mean": float(mass_err.mean()),
        "mass_error_median": float(np.median(mass_err)),
        "cart_error_mean": float(np.abs(mu[:, 0] - y[:, 0]).mean()),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", type=Path, required=True, help="ensemble.pt written by `lvspc train`")
    ap.add_argument("--data", type=Path, help="its dataset (for the simple-model validation group)")
    ap.add_argument("--model", default="cartpole")
    ap.add_argument("--env", default="tether")
    ap.add_argument("--episodes", type=int, default=30)
    ap.add_argument("--steps", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "perception.md")
    ap.add_argument("--json", type=Path, help="also write the numbers as JSON here")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args(argv)

    tick = time.perf_counter()
    registry = load_plugins()
    model = registry.model(args.model)
    env_spec = registry.env(args.env)
    ensemble = load_ensemble(args.checkpoint, model, env_spec.image_spec, torch.device("cpu"))
    frames = rollout_env(args.env, args.episodes, args.steps, args.seed)
    mu, var = predict(ensemble, frames["images"])
    y_env = np.column_stack([frames["cart"], frames["mass"]])
    taut = frames["extension"] >= TAUT
    rows = [summarise(f"tether env, taut (extension ≥ {TAUT})", mu[taut], var[taut], y_env[taut])]
    rows.append(summarise(f"tether env, slack (extension < {TAUT})", mu[~taut], var[~taut], y_env[~taut]))
    if args.data is not None:
        ds = Dataset(args.data)
        seed = int(ensemble.metadata.get("training", {}).get("seed", ds.manifest["seed"]))
        frac = float(ensemble.metadata.get("config", {}).get("val_fraction", 0.1))
        val = validation_trajectories(ds.trajectories, frac, seed)
        vm, vv, vy = [], [], []
        for images, labels in iterate_frames(ds, val, 512):
            m, v = ensemble.predict(images.float() / 255.0)
            vm.append(m.numpy())
            vv.append(v.numpy())
            vy.append(labels.numpy())
        rows.insert(0, summarise("simple model, validation renders", np.concatenate(vm), np.concatenate(vv), np.concatenate(vy)))
    sig_mass = np.sqrt(var[:, 1] + var[:, 2])
    separation = auroc(sig_mass[~taut], sig_mass[taut]) if taut.any() and (~taut).any() else math.nan
    err = np.linalg.norm(mu[:, 1:3] - y_env[:, 1:3], axis=1)
    rank_corr = float(np.corrcoef(sig_mass.argsort().argsort(), err.argsort().argsort())[0, 1])
    elapsed = time.perf_counter() - tick

    cmd = "./dev python benchmarks/perception_taut_slack.py " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        BEGIN,
        f"Command: `{cmd.strip()}` ({elapsed:.0f} s; {platform.processor() or platform.machine()}, shared CPU).",
        "",
        f"Ensemble: `{args.checkpoint}` ({ensemble.members} members); env frames: {len(taut)} from "
        f"{args.episodes} episodes of random actions held 1–6 steps, seed {args.seed}; "
        f"{int(taut.sum())} taut, {int((~taut).sum())} slack. σ = mean predicted standard deviation (m); "
        "errors are distances to the true mass centre / cart (m).",
        "",
        "| frames | n | σ cart | σ mass x | σ mass y | mass error mean | mass error median | cart error mean |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['group']} | {r['frames']} | {r['sigma_cart']:.3f} | {r['sigma_mass_x']:.3f} | "
            f"{r['sigma_mass_y']:.3f} | {r['mass_error_mean']:.3f} | {r['mass_error_median']:.3f} | "
            f"{r['cart_error_mean']:.3f} |"
        )
    lines += [
        "",
        f"σ of the mass position separates slack from taut env frames with AUROC {separation:.3f} "
        f"(0.5 = no better than chance); Spearman correlation of σ with the mass error over all env frames: "
        f"{rank_corr:.3f}.",
        END,
    ]
    block = "\n".join(lines)
    print(block)
    result = {"groups": rows, "auroc_slack_vs_taut": separation, "spearman_sigma_error": rank_corr}
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    if not args.no_write:
        text = args.out.read_text() if args.out.exists() else "# Perception\n"
        pattern = re.compile(re.escape(BEGIN) + ".*?" + re.escape(END), re.S)
        text = pattern.sub(lambda _: block, text) if pattern.search(text) else text.rstrip() + "\n\n" + block + "\n"
        args.out.write_text(text)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
