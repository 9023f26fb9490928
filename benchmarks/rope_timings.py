"""Per-step timings of the rope env (IK, physics, render), reset, the rigid-link renderer and the task cost.

    ./dev python -m benchmarks.rope_timings [--steps 60] [--frames 2048] [--write]

Medians over the steps (each 0.1 s control step = 24 physics substeps at 240 Hz). ``--write`` records the
section "Per-step timings" in docs/rope.md.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
import torch

from benchmarks._report import publish
from lvspc_rigid_link.model import RIGID_LINK_MODEL
from lvspc_rigid_link.renderer import RigidLinkRenderer
from lvspc_rope import geometry
from lvspc_rope.cost import RopeRigidLinkCost
from lvspc_rope.distance_field import compute_distance_field
from lvspc_rope.env import RopeEnv, make_task



def env_timings(resolution: int, steps: int) -> dict[str, float]:
    env = RopeEnv(resolution)
    rng = np.random.default_rng(0)
    resets, ik, physics, render, total = [], [], [], [], []
    for task in env.test_tasks()[:3]:
        t0 = time.perf_counter()
        env.reset(options={"task": task})
        resets.append(time.perf_counter() - t0)
        for _ in range(steps // 3):
            t0 = time.perf_counter()
            env.step(rng.uniform(env.action_low, env.action_high))
            total.append(time.perf_counter() - t0)
            ik.append(env.timings.ik)
            physics.append(env.timings.physics)
            render.append(env.timings.render)
    env.close()
    med = statistics.median
    return {
        "reset": med(resets),
        "ik": med(ik),
        "physics": med(physics),
        "render": med(render),
        "step": med(total),
    }


def renderer_fps(resolution: int, frames: int, threads: int) -> float:
    renderer = RigidLinkRenderer(resolution, threads=threads)
    rng = np.random.default_rng(0)
    states = RIGID_LINK_MODEL.sample_states(rng, frames)
    appearance = renderer.sample_appearance(rng, frames)
    renderer.render(states[:64], {k: v[:64] for k, v in appearance.items()})  # warm-up
    t0 = time.perf_counter()
    renderer.render(states, appearance)
    return frames / (time.perf_counter() - t0)


def cost_time(threads: int, samples: int = 1000, horizon: int = 40) -> float:
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        return _cost_time(samples, horizon)
    finally:
        torch.set_num_threads(before)


def _cost_time(samples: int, horizon: int) -> float:
    cost = RopeRigidLinkCost(make_task(*geometry.test_starts(1)[0]), torch.device("cpu"), torch.float32)
    z = torch.as_tensor(RIGID_LINK_MODEL.sample_states(np.random.default_rng(0), samples * horizon), dtype=torch.float32)
    z = z.reshape(samples, horizon, 6)
    sigma = torch.full_like(z, 0.01)
    with torch.inference_mode():
        cost(z, sigma, z, 1000.0)
        times = []
        for _ in range(10):
            t0 = time.perf_counter()
            cost(z, sigma, z, 1000.0)
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def field_time() -> float:
    t0 = time.perf_counter()
    compute_distance_field(
        geometry.OBSTACLES + (geometry.TABLE,), geometry.GOAL, geometry.FIELD_LOWER, geometry.FIELD_UPPER,
        geometry.FIELD_RESOLUTION, geometry.ROPE_RADIUS,
    )
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="env steps per resolution (over 3 test tasks)")
    parser.add_argument("--frames", type=int, default=2048, help="rigid-link frames per renderer measurement")
    parser.add_argument("--write", action="store_true", help="record the section in docs/rope.md")
    args = parser.parse_args()

    load = os.getloadavg()[0]
    rows = []
    for res in (64, 128):
        t = env_timings(res, args.steps)
        rows.append(
            f"| env `rope{'' if res == 64 else '128'}` {res}×{res} | {1e3 * t['ik']:.1f} | {1e3 * t['physics']:.1f} | "
            f"{1e3 * t['render']:.1f} | {1e3 * t['step']:.1f} | {1e3 * t['reset']:.0f} |"
        )
    fps = {(res, th): renderer_fps(res, args.frames if res == 64 else args.frames // 4, th) for res in (64, 128) for th in (1, 2)}
    lines = [
        "Env, medians per 0.1 s control step (random actions, 3 test tasks):",
        "",
        "| | IK (ms) | physics, 24 substeps (ms) | render RGBD (ms) | whole step (ms) | reset (ms) |",
        "|---|---:|---:|---:|---:|---:|",
        *rows,
        "",
        "Rigid-link renderer (ray casting in torch, batches of 256):",
        "",
        "| resolution | frames/s, 1 torch thread (the default) | frames/s, 2 torch threads |",
        "|---|---:|---:|",
        *[f"| {res}×{res} | {fps[(res, 1)]:.0f} | {fps[(res, 2)]:.0f} |" for res in (64, 128)],
        "",
        "Task cost for K·T = 1000·40 links (distance field + collision + uncertainty): "
        f"{1e3 * cost_time(1):.1f} ms with 1 torch thread, {1e3 * cost_time(2):.1f} ms with 2. "
        f"Distance field (grid {geometry.FIELD_RESOLUTION} m, Dijkstra): {1e3 * field_time():.0f} ms, once per process.",
    ]
    publish("Per-step timings", lines, "rope.md", load, args.write)


if __name__ == "__main__":
    main()
