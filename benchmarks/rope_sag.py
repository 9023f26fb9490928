"""How far the rope env's rope hangs below its chord: the range the rigid-link renderer's sag must cover.

    ./dev python benchmarks/rope_sag.py [--write]

Rolls each of the 10 test starts for 30 steps of uniform random gripper displacements (±2 cm per step) and
records, every 5 steps, the gripper distance and the rope centre's offset from the grippers' midpoint: below it
(sag, along −y) and sideways (along z). ``--write`` replaces the "Rope sag" section of docs/rope.md.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from _report import publish
from lvspc_rope import layout
from lvspc_rope.env import RopeEnv


def measure(steps: int, every: int, seed: int) -> np.ndarray:
    """Rows of (gripper distance / rope length, sag below the chord's midpoint, sideways offset), metres."""
    env = RopeEnv(64)
    rng = np.random.default_rng(seed)
    rows = []
    try:
        for task in env.test_tasks():
            env.reset(options={"task": task})
            for k in range(steps):
                env.step(rng.uniform(-0.02, 0.02, 6))
                if k % every == every - 1:
                    g = env.gripper_positions()
                    offset = env.rope_centre() - 0.5 * (g[:3] + g[3:])
                    rows.append((np.linalg.norm(g[3:] - g[:3]) / layout.ROPE_LENGTH, -offset[1], offset[2]))
    finally:
        env.close()
    return np.asarray(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="replace the section in docs/rope.md")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    rows = measure(args.steps, args.every, args.seed)
    q = lambda col: np.percentile(rows[:, col], [0, 10, 50, 90, 100])  # noqa: E731
    lines = [
        f"{len(rows)} samples (10 test starts × {args.steps // args.every}), random gripper displacements ±2 cm per step:",
        "",
        "| | min | 10 % | median | 90 % | max |",
        "|---|---:|---:|---:|---:|---:|",
        "| gripper distance / rope length | " + " | ".join(f"{v:.2f}" for v in q(0)) + " |",
        "| rope centre below the chord's midpoint (m) | " + " | ".join(f"{v:.3f}" for v in q(1)) + " |",
        "| rope centre sideways (z, m) | " + " | ".join(f"{v:+.3f}" for v in q(2)) + " |",
        "",
        "The rigid-link renderer draws the link sagging by U(0, 0.12) m, its sag plane swung by U(−0.6, 0.6) rad.",
    ]
    publish("Rope sag", lines, "rope.md", load, args.write)


if __name__ == "__main__":
    main()
