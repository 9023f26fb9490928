"""The figure of docs/rope.md: env RGB and depth frames beside rigid-link renders of the same gripper states.

    ./dev python benchmarks/rope_frames.py [--resolution 64]

Columns: four moments of the rope env (two test starts, and a test start after lowering the grippers into
the gap). Rows: env RGB, env depth, then the rigid-link renderer drawing the env's gripper positions
(z = [p_L, p_R]) under two randomized appearances each (RGB, depth). Writes docs/img/rope_frames.png.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from lvspc_rigid_link.renderer import RigidLinkRenderer
from lvspc_rope.env import RopeEnv

OUT = Path(__file__).resolve().parent.parent / "docs" / "img" / "rope_frames.png"


def env_frames(resolution: int) -> tuple[list[np.ndarray], list[np.ndarray], list[str]]:
    env = RopeEnv(resolution)
    tasks = env.test_tasks()
    frames, states, labels = [], [], []
    for i in (0, 3):
        obs, info = env.reset(options={"task": tasks[i]})
        frames.append(obs)
        states.append(info["gripper_positions"])
        labels.append(f"test start {i}")
    obs, info = env.reset(options={"task": tasks[5]})
    goal_above = np.array([0.0, 0.16, 0.0])
    for k in range(40):  # servo both grippers toward their places beside the gap, then lower them
        g = info["gripper_positions"]
        half = 0.5 * np.linalg.norm(g[3:] - g[:3])
        target = np.concatenate([goal_above - [half, 0, 0], goal_above + [half, 0, 0]])
        target[[1, 4]] = np.maximum(target[[1, 4]], 0.30 if k < 15 else 0.0)
        obs, _, terminated, _, info = env.step(np.clip(target - g, -0.03, 0.03))
        if k in (14, 39) or terminated:
            frames.append(obs)
            states.append(info["gripper_positions"])
            labels.append(f"start 5, step {k + 1}" + (" (goal)" if terminated else ""))
        if terminated:
            break
    env.close()
    return frames, states, labels


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--resolution", type=int, default=64, choices=(64, 128))
    args = parser.parse_args()
    frames, states, labels = env_frames(args.resolution)
    renderer = RigidLinkRenderer(args.resolution)
    rng = np.random.default_rng(4)
    renders = [renderer.render(np.repeat(s[None], 2, axis=0), renderer.sample_appearance(rng, 2)) for s in states]
    cols = len(frames)
    rows = [
        ("env RGB", [f[:3].transpose(1, 2, 0) for f in frames]),
        ("env depth", [f[3] for f in frames]),
        ("rigid link RGB (a)", [r[0, :3].transpose(1, 2, 0) for r in renders]),
        ("rigid link depth (a)", [r[0, 3] for r in renders]),
        ("rigid link RGB (b)", [r[1, :3].transpose(1, 2, 0) for r in renders]),
        ("rigid link depth (b)", [r[1, 3] for r in renders]),
    ]
    fig, axes = plt.subplots(len(rows), cols, figsize=(2.1 * cols, 2.1 * len(rows)))
    for r, (name, images) in enumerate(rows):
        for c, image in enumerate(images):
            ax = axes[r, c]
            ax.imshow(image, cmap="gray" if image.ndim == 2 else None, vmin=0.0, vmax=1.0, interpolation="nearest")
            ax.set_xticks([])
            ax.set_yticks([])
            if r == 0:
                ax.set_title(labels[c], fontsize=8)
            if c == 0:
                ax.set_ylabel(name, fontsize=8)
    fig.suptitle(f"rope env vs rigid-link renderer, same gripper states, {args.resolution}×{args.resolution}", fontsize=9)
    fig.tight_layout()
    OUT.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(OUT, dpi=110)
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
