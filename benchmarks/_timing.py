"""What the dynamics benchmarks time, written once: an open-loop rollout and the median of repeated calls."""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable

import torch


def rollout(step: Callable[..., torch.Tensor], z0: torch.Tensor, controls: torch.Tensor, rho: torch.Tensor) -> torch.Tensor:
    """``step`` applied along ``controls [B, T, k]`` from ``z0 [B, n]``: what MPPI asks of a model per command."""
    z = z0
    for t in range(controls.shape[1]):
        z = step(z, controls[:, t], rho)
    return z


def median_seconds(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``repeats`` calls of ``fn``, after one untimed warm-up call."""
    fn()
    samples = []
    for _ in range(repeats):
        tick = time.perf_counter()
        fn()
        samples.append(time.perf_counter() - tick)
    return statistics.median(samples)
