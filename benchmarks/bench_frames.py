"""Frames to images: the cost of ``lvspc_core.bridges.gym_import.frames_to_images`` on a Gymnasium env's large frames.

    ./dev python -m benchmarks.bench_frames [--repeats 200] [--write]

``GymnasiumEnv`` converts every rendered frame to the env's image spec. Envs that render only large frames
(``Pendulum-v1`` and the other pygame classic-control envs: 500×500; MuJoCo envs default to 480×480 unless
given ``width``/``height``) pay a resize per step. Timed per frame, one frame per call as ``GymnasiumEnv``
calls it, for a 64×64 grayscale and RGB spec: the shipped path against the channels-first path it replaced
(written out below as the baseline), and the largest difference between their images. ``--write`` records
the table in docs/performance.md (section "Frames to images").
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
import torch.nn.functional as F

from benchmarks._report import parse_args, publish
from lvspc_core.bridges.gym_import import LUMA, frames_to_images
from lvspc_core.contracts.specs import ImageSpec

SPECS = {"gray 64×64": ImageSpec(64, 64), "RGB 64×64": ImageSpec(64, 64, streams=(3,), stream_names=("rgb",))}
SOURCES = {"Pendulum-v1, 500×500": (500, 500), "MuJoCo default, 480×480": (480, 480), "at the spec, 64×64": (64, 64)}


def channels_first(frames: np.ndarray, spec: ImageSpec) -> np.ndarray:
    """The baseline: float conversion and scaling of the whole frame, channels first, then the luma and the resize."""
    x = torch.from_numpy(np.ascontiguousarray(frames, dtype=np.float32) / 255.0).permute(0, 3, 1, 2)
    if spec.channels == 1:
        x = (x * torch.tensor(LUMA, dtype=x.dtype).view(1, 3, 1, 1)).sum(dim=1, keepdim=True)
    if tuple(x.shape[-2:]) != (spec.height, spec.width):
        x = F.interpolate(x, size=(spec.height, spec.width), mode="area")
    return (spec.low + (spec.high - spec.low) * x).clamp(spec.low, spec.high).numpy()


def median_ms(convert: Callable[[np.ndarray, ImageSpec], np.ndarray], frame: np.ndarray, spec: ImageSpec, repeats: int) -> float:
    convert(frame, spec)  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        convert(frame, spec)
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    args = parse_args(parser, threads=1)
    load = os.getloadavg()[0]
    rng = np.random.default_rng(args.seed)
    lines = [
        "`GymnasiumEnv` converts each rendered frame to the env's image spec (`frames_to_images`); median ms per",
        f"frame over {args.repeats} calls of one frame each:",
        "",
        "| rendered frame | image spec | shipped (ms) | channels first, before (ms) | speed-up | max abs difference |",
        "|---|---|---|---|---|---|",
    ]
    for source, (h, w) in SOURCES.items():
        frame = rng.integers(0, 256, size=(1, h, w, 3), dtype=np.uint8)
        for name, spec in SPECS.items():
            fast = median_ms(frames_to_images, frame, spec, args.repeats)
            slow = median_ms(channels_first, frame, spec, args.repeats)
            diff = float(np.abs(frames_to_images(frame, spec) - channels_first(frame, spec)).max())
            lines.append(f"| {source} | {name} | {fast:.2f} | {slow:.2f} | {slow / fast:.1f}× | {diff:.1e} |")
    lines += [
        "",
        "Where the env can render at the spec's size (MuJoCo envs take `width` and `height`), do: no resize, the",
        "sharpest image. Pygame envs (`Pendulum-v1`, `CartPole-v1`) render 500×500 or 600×400 only.",
    ]
    publish("Frames to images", lines, "performance.md", load, args.write)


if __name__ == "__main__":
    torch.set_grad_enabled(False)
    main()
