"""Shortest-path distance to the goal around the obstacles, on a 3-D grid (paper: rope cost ``distToGoal``).

The rope's centre is treated as a point. The workspace is discretised into a regular grid; nodes inside an
obstacle (inflated by the rope radius) are removed; the remaining nodes form a 26-connected graph (every
neighbour of the 3×3×3 cube, edge length h, h√2 or h√3), and Dijkstra (``scipy.sparse.csgraph``) gives each
node's path length to the goal node. Behind an obstacle the value is the length of the way around it, which
the Euclidean distance is not.

Values at removed nodes are filled with the value of the nearest free node plus the straight distance to it,
so the interpolated field has no jump at a wall and a point inside an obstacle still has a gradient out of it
(toward its nearest free side; where two free sides are equally near, deep inside, the field has a ridge). Points outside the grid are clamped to it and pay the distance they were moved. The field is
computed once per process (about a second; see ``docs/rope.md``) and queried in numpy for the environment
cost and in torch for the batched MPPI cost.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import dijkstra

from lvspc_rope import geometry
from lvspc_rope.geometry import Box


@dataclass(frozen=True)
class DistanceField:
    """Path length to the goal sampled on grid nodes ``lower + h·(i, j, k)``."""

    lower: np.ndarray  # [3]
    resolution: float
    values: np.ndarray  # [nx, ny, nz] float64
    free: np.ndarray  # [nx, ny, nz] bool: node outside every (inflated) obstacle

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self.values.shape)  # type: ignore[return-value]

    @property
    def upper(self) -> np.ndarray:
        return self.lower + self.resolution * (np.asarray(self.shape) - 1)

    def node(self, index: Sequence[int]) -> np.ndarray:
        return self.lower + self.resolution * np.asarray(index, dtype=np.float64)

    def __call__(self, points: np.ndarray) -> np.ndarray:
        """Trilinear interpolation at world points ``[..., 3]`` (numpy, float64)."""
        p = np.asarray(points, dtype=np.float64)
        clamped = np.clip(p, self.lower, self.upper)
        outside = np.linalg.norm(p - clamped, axis=-1)
        g = (clamped - self.lower) / self.resolution
        n = np.asarray(self.shape)
        i0 = np.clip(np.floor(g).astype(np.int64), 0, n - 2)
        f = g - i0
        out = np.zeros(p.shape[:-1])
        for dx, dy, dz in itertools.product((0, 1), repeat=3):
            w = (
                (f[..., 0] if dx else 1 - f[..., 0])
                * (f[..., 1] if dy else 1 - f[..., 1])
                * (f[..., 2] if dz else 1 - f[..., 2])
            )
            out += w * self.values[i0[..., 0] + dx, i0[..., 1] + dy, i0[..., 2] + dz]
        return out + outside

    def torch(self, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32) -> TorchDistanceField:
        return TorchDistanceField(self, torch.device(device), dtype)


class TorchDistanceField:
    """The same trilinear query, batched in torch (MPPI evaluates K·T = 40,000 points per command)."""

    def __init__(self, field: DistanceField, device: torch.device, dtype: torch.dtype) -> None:
        self.lower = torch.as_tensor(field.lower, device=device, dtype=dtype)
        self.upper = torch.as_tensor(field.upper, device=device, dtype=dtype)
        self.resolution = field.resolution
        self.shape = field.shape
        self.flat = torch.as_tensor(field.values, device=device, dtype=dtype).reshape(-1)
        nx, ny, nz = field.shape
        self._strides = (ny * nz, nz, 1)
        self._max_index = torch.tensor([nx - 2, ny - 2, nz - 2], device=device)

    def __call__(self, points: torch.Tensor) -> torch.Tensor:
        clamped = torch.maximum(torch.minimum(points, self.upper), self.lower)
        outside = torch.linalg.vector_norm(points - clamped, dim=-1)
        g = (clamped - self.lower) / self.resolution
        i0 = torch.minimum(torch.floor(g).long().clamp_min(0), self._max_index)
        f = g - i0.to(g.dtype)
        sx, sy, sz = self._strides
        base = i0[..., 0] * sx + i0[..., 1] * sy + i0[..., 2] * sz
        out = torch.zeros_like(outside)
        for dx, dy, dz in itertools.product((0, 1), repeat=3):
            w = (
                (f[..., 0] if dx else 1 - f[..., 0])
                * (f[..., 1] if dy else 1 - f[..., 1])
                * (f[..., 2] if dz else 1 - f[..., 2])
            )
            out = out + w * self.flat[base + (dx * sx + dy * sy + dz * sz)]
        return out + outside


def compute_distance_field(
    obstacles: Sequence[Box],
    goal: Sequence[float],
    lower: Sequence[float],
    upper: Sequence[float],
    resolution: float,
    inflation: float,
) -> DistanceField:
    """Dijkstra from the goal node over the 26-connected grid of free nodes (the grid is shifted so that the
    goal is a node, and grown to cover ``[lower, upper]``)."""
    g = np.asarray(goal, dtype=np.float64)
    # align the grid on the goal (a node sits exactly on it, so the field is 0 there), covering [lower, upper]
    lo = g - resolution * np.ceil((g - np.asarray(lower, dtype=np.float64)) / resolution - 1e-9)
    counts = np.ceil((np.asarray(upper, dtype=np.float64) - lo) / resolution - 1e-9).astype(int) + 1
    axes = [lo[a] + resolution * np.arange(counts[a]) for a in range(3)]
    gx, gy, gz = np.meshgrid(*axes, indexing="ij")
    nodes = np.stack([gx, gy, gz], axis=-1)
    free = np.ones(tuple(counts), dtype=bool)
    for box in obstacles:
        inside = np.all((nodes > box.lower - inflation) & (nodes < box.upper + inflation), axis=-1)
        free &= ~inside
    goal_index = tuple(np.rint((g - lo) / resolution).astype(int))
    if not all(0 <= goal_index[a] < counts[a] for a in range(3)) or not free[goal_index]:
        raise ValueError(f"goal {tuple(goal)} is outside the grid or inside an obstacle")

    flat = np.arange(free.size).reshape(free.shape)
    rows, cols, weights = [], [], []
    for offset in itertools.product((-1, 0, 1), repeat=3):
        if offset <= (0, 0, 0):  # each undirected edge once: the 13 lexicographically positive offsets
            continue
        src = tuple(slice(max(0, -o), counts[a] - max(0, o)) for a, o in enumerate(offset))
        dst = tuple(slice(max(0, o), counts[a] - max(0, -o)) for a, o in enumerate(offset))
        both = free[src] & free[dst]
        rows.append(flat[src][both])
        cols.append(flat[dst][both])
        weights.append(np.full(int(both.sum()), resolution * float(np.linalg.norm(offset))))
    graph = coo_matrix(
        (np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))), shape=(free.size, free.size)
    ).tocsr()
    dist = dijkstra(graph, directed=False, indices=int(flat[goal_index])).reshape(free.shape)

    reached = free & np.isfinite(dist)
    # every node that no path reaches takes its nearest reached node's value plus the straight distance
    gap, nearest = ndimage.distance_transform_edt(~reached, sampling=resolution, return_indices=True)
    values = np.where(reached, dist, dist[tuple(nearest)] + gap)
    return DistanceField(lower=lo, resolution=float(resolution), values=values, free=free)


@functools.lru_cache(maxsize=4)
def rope_distance_field(
    resolution: float = geometry.FIELD_RESOLUTION,
    obstacles: tuple[geometry.Box, ...] = geometry.OBSTACLES,
    goal: tuple[float, float, float] = geometry.GOAL,
) -> DistanceField:
    """The rope task's field (the task's obstacles and goal unless told otherwise), computed once per process."""
    return compute_distance_field(
        obstacles + (geometry.TABLE,),
        goal,
        geometry.FIELD_LOWER,
        geometry.FIELD_UPPER,
        resolution,
        inflation=geometry.ROPE_RADIUS,
    )
