"""How closely the free-ends model's hanging curve follows the rope env's rope, beside the rigid link's straight one.

    ./dev python -m benchmarks.rope_free_ends_fit [--steps 30] [--every 5] [--write]

Rolls each of the 10 test starts for ``--steps`` steps of uniform random actions over the env's whole action
range (as ``lvspc select`` logs them) and, every ``--every`` steps, compares the env's 19 rope nodes (its ends
and the joints between its 18 capsules, evenly spaced along it) with 19 points evenly spaced along the
catenary of the rope's length through the gripper positions (:func:`lvspc_free_ends.curve.hanging_curve`,
unswung), and with 19 points evenly spaced on the straight segment between the grippers (the rigid link).
``--write`` records the section "Free-ends curve against the env's rope" in docs/rope.md.
"""

from __future__ import annotations

import argparse
import os

import numpy as np
import torch

from benchmarks._report import publish
from lvspc_free_ends.curve import hanging_curve
from lvspc_rope import geometry
from lvspc_rope.env import RopeEnv


def measure(steps: int, every: int, seed: int) -> np.ndarray:
    """Rows: distance / rope length, env sag, curve sag (m, rope centre below the grippers' midpoint), node RMS
    distance to the curve and to the straight segment, mean distance of the rope's ends to the grippers (m)."""
    env = RopeEnv(64)
    rng = np.random.default_rng(seed)
    rows = []
    try:
        for task in env.test_tasks():
            env.reset(options={"task": task})
            for k in range(steps):
                env.step(rng.uniform(env.action_low, env.action_high))
                if k % every != every - 1:
                    continue
                grippers, nodes = env.gripper_positions(), env.rope_nodes()
                left, right = grippers[:3], grippers[3:]
                curve = hanging_curve(torch.tensor(left[None]), torch.tensor(right[None]), geometry.ROPE_LENGTH, len(nodes))
                curve = curve[0].numpy()
                straight = left + np.linspace(0.0, 1.0, len(nodes))[:, None] * (right - left)
                middle = 0.5 * (left[1] + right[1])
                rms = lambda points: float(np.sqrt(np.mean(np.sum((nodes - points) ** 2, axis=1))))  # noqa: E731
                rows.append(
                    (
                        np.linalg.norm(right - left) / geometry.ROPE_LENGTH,
                        middle - nodes[len(nodes) // 2, 1],
                        middle - curve[len(nodes) // 2, 1],
                        rms(curve),
                        rms(straight),
                        0.5 * (np.linalg.norm(nodes[0] - left) + np.linalg.norm(nodes[-1] - right)),
                    )
                )
    finally:
        env.close()
    return np.asarray(rows)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=30)
    parser.add_argument("--every", type=int, default=5)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--write", action="store_true", help="record the section in docs/rope.md")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    rows = measure(args.steps, args.every, args.seed)
    quantiles = lambda col, fmt: " | ".join(format(v, fmt) for v in np.percentile(rows[:, col], [0, 10, 50, 90, 100]))  # noqa: E731
    lines = [
        f"{len(rows)} samples (10 test starts × {args.steps // args.every}), uniform random actions over the env's range:",
        "",
        "| | min | 10 % | median | 90 % | max |",
        "|---|---:|---:|---:|---:|---:|",
        f"| gripper distance / rope length | {quantiles(0, '.2f')} |",
        f"| env: rope centre below the grippers' midpoint (m) | {quantiles(1, '.3f')} |",
        f"| free-ends curve: the same (m) | {quantiles(2, '.3f')} |",
        f"| env − curve, rope centre height (m) | {' | '.join(format(v, '+.3f') for v in np.percentile(rows[:, 2] - rows[:, 1], [0, 10, 50, 90, 100]))} |",
        f"| node RMS distance to the free-ends curve (m) | {quantiles(3, '.3f')} |",
        f"| node RMS distance to the straight segment (m) | {quantiles(4, '.3f')} |",
        f"| env: rope end to its gripper (m) | {quantiles(5, '.3f')} |",
    ]
    publish("Free-ends curve against the env's rope", lines, "rope.md", load, args.write)


if __name__ == "__main__":
    main()
