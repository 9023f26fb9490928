"""Cart-pole renderer throughput: 100,000 randomized 64×64 frames (the paper's tether data set), batched.

    ./dev python -m benchmarks.bench_renderer [--frames 100000] [--batch 256] [--threads 1 2] [--write]

States are the plugin's own rollout start states (mass in view) and appearances are sampled per frame, as
offline collection does (lvspc_core.perception.data renders batches of 256). The budget is 100k frames in
under 60 s on the 2-core development machine. Each torch intra-op thread count (the renderer's ``threads``, default 1) in ``--threads`` is timed
separately: on a loaded machine two threads can be far slower than one (OpenMP waits for a descheduled
thread at every op). ``--write`` records the result in docs/performance.md (section "Cart-pole renderer")
and saves a grid of 16 randomized renders to docs/img/cartpole_renders.png.
"""

from __future__ import annotations

import argparse
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from benchmarks._report import DOCS, publish
from lvspc_core.contracts.registry import load_plugins

BUDGET_S = 60.0
BUDGET_FRAMES = 100_000


@dataclass(frozen=True)
class Timing:
    threads: int
    appearance_s: float
    render_s: float
    cpu_s: float

    @property
    def total_s(self) -> float:
        return self.appearance_s + self.render_s


def time_frames(renderer, states: np.ndarray, batch: int, threads: int, seed: int = 0) -> Timing:
    renderer.threads = threads
    rng = np.random.default_rng(seed)
    renderer.render(states[:batch], renderer.sample_appearance(rng, batch))  # warm-up
    t_appearance = t_render = 0.0
    cpu_start = time.process_time()
    for start in range(0, len(states), batch):
        rows = states[start : start + batch]
        t0 = time.perf_counter()
        appearance = renderer.sample_appearance(rng, len(rows))
        t1 = time.perf_counter()
        renderer.render(rows, appearance)
        t2 = time.perf_counter()
        t_appearance += t1 - t0
        t_render += t2 - t1
    return Timing(threads, t_appearance, t_render, time.process_time() - cpu_start)


def save_grid(renderer, model, path: Path, seed: int = 1) -> None:
    """4 × 4 randomized renders of sampled states, upscaled ×4 (nearest) for reading."""
    import imageio.v3 as iio

    rng = np.random.default_rng(seed)
    z0, _ = model.sample_rollout_inputs(rng, 16, 1)
    images = renderer.render(z0, renderer.sample_appearance(rng, 16))[:, 0]
    rows = [np.concatenate(list(images[i * 4 : (i + 1) * 4]), axis=1) for i in range(4)]
    grid = np.kron(np.concatenate(rows, axis=0), np.ones((4, 4)))
    path.parent.mkdir(parents=True, exist_ok=True)
    iio.imwrite(path, np.rint(grid * 255).astype(np.uint8))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=BUDGET_FRAMES)
    parser.add_argument("--batch", type=int, default=256, help="frames per render call")
    parser.add_argument("--threads", type=int, nargs="+", default=[1, torch.get_num_threads()])
    parser.add_argument("--write", action="store_true", help="record in docs/performance.md and save the grid")
    args = parser.parse_args()

    registry = load_plugins()
    spec = registry.renderer("cartpole_front")
    model = registry.model(spec.model)
    renderer = spec.factory()
    states, _ = model.sample_rollout_inputs(np.random.default_rng(0), args.frames, 1)
    load_before = os.getloadavg()[0]
    timings = [time_frames(renderer, states, args.batch, t) for t in dict.fromkeys(args.threads)]

    best = min(timings, key=lambda t: t.total_s)
    projected = BUDGET_FRAMES / (args.frames / best.total_s)
    verdict = "within" if projected < BUDGET_S else "OVER"
    lines = [
        f"`{spec.name}` ({spec.image_spec.height}×{spec.image_spec.width} grayscale, torch CPU float32), "
        f"{args.frames:,} frames in batches of {args.batch}, appearance sampled per frame:",
        "",
        "| torch threads | sample_appearance (s) | render (s) | total (s) | frames/s | CPU time (s) | frames per CPU-s |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for t in timings:
        lines.append(
            f"| {t.threads} | {t.appearance_s:.2f} | {t.render_s:.2f} | {t.total_s:.2f} | "
            f"{args.frames / t.total_s:,.0f} | {t.cpu_s:.1f} | {args.frames / t.cpu_s:,.0f} |"
        )
    lines += [
        "",
        f"Best: 100,000 frames in {projected:.1f} s with {best.threads} thread(s): {verdict} the "
        f"{BUDGET_S:.0f} s budget.",
        "",
        "Frames per CPU-second are the steadier figure where other work shares the cores.",
        "",
        "![16 randomized cart-pole renders](img/cartpole_renders.png)",
    ]
    publish("Cart-pole renderer", lines, "performance.md", load_before, args.write)
    if args.write:
        save_grid(renderer, model, DOCS / "img" / "cartpole_renders.png")


if __name__ == "__main__":
    main()
