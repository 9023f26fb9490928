"""Frames per second of the two rope models' renderers: the rigid link's and the free ends', side by side.

    ./dev python -m benchmarks.bench_rope_renderers [--frames 1024] [--repeats 3] [--write]

Each renderer draws its own model's sampled states (as offline collection does) under freshly sampled
appearances, 1 torch thread (the renderers' default), in batches of 256; the two are timed in alternation,
``--repeats`` times, and the best of each is kept, so a load that comes and goes weighs on both alike;
frames per CPU-second are reported beside frames per second.
``--write`` records the section "Free-ends renderer speed" in docs/rope.md.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks._report import publish
from lvspc_core.contracts.registry import Registry, load_plugins

PAIRS = (("rigid_link_overhead64", "free_ends_overhead64"), ("rigid_link_overhead128", "free_ends_overhead128"))
BATCH = 256


def frames_per_second(registry: Registry, name: str, frames: int, seed: int = 0) -> tuple[float, float]:
    """Frames per wall-clock second and per CPU-second of the named renderer on its model's sampled states."""
    spec = registry.renderer(name)
    renderer = spec.factory()
    states = registry.model(spec.model).sample_states(np.random.default_rng(seed), frames)
    rng = np.random.default_rng(seed + 1)
    renderer.render(states[:BATCH], renderer.sample_appearance(rng, BATCH))  # warm-up
    wall, cpu = time.perf_counter(), time.process_time()
    for first in range(0, frames, BATCH):
        rows = states[first : first + BATCH]
        renderer.render(rows, renderer.sample_appearance(rng, len(rows)))
    return frames / (time.perf_counter() - wall), frames / (time.process_time() - cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1024, help="frames per measurement at 64×64 (a quarter at 128×128)")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--write", action="store_true", help="record the section in docs/rope.md")
    args = parser.parse_args()

    registry = load_plugins()
    load_before = os.getloadavg()[0]
    lines = [
        "| resolution | rigid link, frames/s | free ends, frames/s | rigid link, frames per CPU-s | free ends, frames per CPU-s | free ends / rigid link (CPU) |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for rigid, free in PAIRS:
        frames = args.frames if rigid.endswith("64") else max(BATCH, args.frames // 4)
        wall = {rigid: 0.0, free: 0.0}
        cpu = {rigid: 0.0, free: 0.0}
        for _ in range(args.repeats):
            for name in (rigid, free):
                per_wall, per_cpu = frames_per_second(registry, name, frames)
                wall[name], cpu[name] = max(wall[name], per_wall), max(cpu[name], per_cpu)
        size = rigid.removeprefix("rigid_link_overhead")
        lines.append(
            f"| {size}×{size} | {wall[rigid]:,.0f} | {wall[free]:,.0f} | {cpu[rigid]:,.0f} | {cpu[free]:,.0f} | "
            f"{cpu[free] / cpu[rigid]:.2f} |"
        )
    lines += ["", "Frames per CPU-second (one torch thread) are the steadier figure where other work shares the cores."]
    publish("Free-ends renderer speed", lines, "rope.md", load_before, args.write)


if __name__ == "__main__":
    main()
