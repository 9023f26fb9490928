"""Planar geometry of the task, shared by the environment cost (true positions) and the cart-pole task cost.

One implementation serves both so that "touching the target", "goal reached" and "off screen" mean the same
thing to the controller's cost as to the environment that ends the episode. Every function takes numpy
arrays or torch tensors (the env calls it with float64 numpy on a handful of points per substep, MPPI with
``[K, T, 2]`` tensors) and returns the same kind; points are ``[..., 2]`` world (x, y).
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

from lvspc_tether import geometry as g

Array = TypeVar("Array", np.ndarray, torch.Tensor)


def _amin(x: Array, axis: int) -> Array:
    if isinstance(x, torch.Tensor):
        return x.amin(dim=axis)
    return np.min(x, axis=axis)


def _hypot(x: Array, y: Array) -> Array:
    return (x * x + y * y) ** 0.5


def point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance ``[...]`` from points p to segments a–b (all ``[..., 2]``, broadcast); a = b is a point.

    Written on the x and y columns: elementwise ops on ``[K, T]`` tensors are several times cheaper than the
    same ops on ``[K, T, 2]`` with a reduction over the last axis.
    """
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    px, py = p[..., 0] - a[..., 0], p[..., 1] - a[..., 1]
    t = ((px * dx + py * dy) / (dx * dx + dy * dy + 1e-12)).clip(0.0, 1.0)
    return _hypot(px - t * dx, py - t * dy)


def polyline_distance(points: Array, centre: Array) -> Array:
    """Least distance ``[...]`` from ``centre [..., 2]`` to the polyline through ``points [..., P, 2]``."""
    dist = point_segment_distance(centre[..., None, :], points[..., :-1, :], points[..., 1:, :])
    return _amin(dist, -1)


def tether_hits_target(points: Array, centre: Array, radius: float = g.TARGET_RADIUS) -> Array:
    """Bool ``[...]``: the tether polyline (a capsule of radius TETHER_RADIUS) overlaps the target disk."""
    return polyline_distance(points, centre) < radius + g.TETHER_RADIUS


def mass_attachment(cart: Array, mass: Array) -> Array:
    """Where a straight tether from the cart pivot meets the mass surface (its end segment stops there)."""
    d = mass - cart
    return mass - g.MASS_RADIUS * d / (_hypot(d[..., 0], d[..., 1])[..., None] + 1e-12)


def pole_hits_target(cart: Array, mass: Array, centre: Array, radius: float = g.TARGET_RADIUS) -> Array:
    """Bool ``[...]``: the straight pole from the cart pivot to the mass surface overlaps the target disk.

    The mass disk itself overlapping the target is the goal, not a collision, so the pole stops at the mass
    surface: counting the mass too would make every goal state a collision.
    """
    points_a = cart
    points_b = mass_attachment(cart, mass)
    return point_segment_distance(centre, points_a, points_b) < radius + g.TETHER_RADIUS


def cart_hits_target(cart: Array, centre: Array, radius: float = g.TARGET_RADIUS) -> Array:
    """Bool ``[...]``: the cart box (CART_HALF_SIZE around the pivot) overlaps the target disk.

    The sampler keeps targets below the cart, so only hand-made tasks can trigger it.
    """
    hw, hh = g.CART_HALF_SIZE
    dx = (abs(centre[..., 0] - cart[..., 0]) - hw).clip(0.0, None)
    dy = (abs(centre[..., 1] - cart[..., 1]) - hh).clip(0.0, None)
    return _hypot(dx, dy) < radius


def distance_to_goal(mass: Array, goal: Array) -> Array:
    """Euclidean distance ``[...]`` from the mass centre to the goal (target centre)."""
    return _hypot(mass[..., 0] - goal[..., 0], mass[..., 1] - goal[..., 1])


def goal_reached(mass: Array, goal: Array, radius: float = g.TARGET_RADIUS) -> Array:
    """Bool ``[...]``: the mass disk overlaps the target disk (centres within radius + MASS_RADIUS)."""
    return distance_to_goal(mass, goal) < radius + g.MASS_RADIUS


def off_screen(point: Array) -> Array:
    """Bool ``[...]``: the point lies outside the camera's view (VIEW_X × VIEW_Y)."""
    x, y = point[..., 0], point[..., 1]
    return (x < g.VIEW_X[0]) | (x > g.VIEW_X[1]) | (y < g.VIEW_Y[0]) | (y > g.VIEW_Y[1])
