"""Batched collision test of rigid links (segments with a radius) against the task's axis-aligned boxes.

The cost's ``checkCollision`` (paper: "a collision-check for the rigid-link approximation") runs on every
step of every MPPI trajectory, 40,000 links per command, so it is a slab test in torch: the segment
p₀ + s·(p₁ − p₀), s ∈ [0, 1], meets a box iff the parameter intervals of its three slabs overlap inside
[0, 1]. The link's radius is handled by inflating each box by it — exact on the faces, conservative (a
little too large) at edges and corners, which is the safe side for a penalty.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from lvspc_rope.geometry import Box

_TINY = 1e-12


def box_bounds(
    boxes: Sequence[Box], inflate: float, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32
) -> tuple[torch.Tensor, torch.Tensor]:
    """Lower and upper corners ``[NB, 3]`` of the boxes grown by ``inflate`` on every side."""
    lower = torch.tensor([list(b.lower - inflate) for b in boxes], device=device, dtype=dtype)
    upper = torch.tensor([list(b.upper + inflate) for b in boxes], device=device, dtype=dtype)
    return lower, upper


def segment_box_hits(p0: torch.Tensor, p1: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Bool ``[..., NB]``: segment p₀p₁ (``[..., 3]`` each) intersects box i (``lower/upper [NB, 3]``)."""
    d = (p1 - p0)[..., None, :]
    start = p0[..., None, :]
    # A slab the segment runs parallel to holds it for every s or for none: dividing by a tiny stand-in for
    # d = 0 instead tilts the line, and a segment lying on a box's face would then miss the box.
    parallel = d.abs() < _TINY
    safe = torch.where(parallel, torch.ones_like(d), d)
    t1 = (lower - start) / safe
    t2 = (upper - start) / safe
    within = (start >= lower) & (start <= upper)
    always = torch.where(within, -torch.inf, torch.inf)
    enter = torch.where(parallel, always, torch.minimum(t1, t2)).amax(dim=-1)
    leave = torch.where(parallel, -always, torch.maximum(t1, t2)).amin(dim=-1)
    return (enter <= leave) & (leave >= 0.0) & (enter <= 1.0)


def segment_collides(p0: torch.Tensor, p1: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor) -> torch.Tensor:
    """Bool ``[...]``: the segment meets any of the boxes."""
    return segment_box_hits(p0, p1, lower, upper).any(dim=-1)
