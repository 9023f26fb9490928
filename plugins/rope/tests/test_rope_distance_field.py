"""The grid distance field: exact 26-connected path lengths in free space, detours around obstacles, and
numpy and torch interpolation that agree and reproduce the node values."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lvspc_rope import geometry
from lvspc_rope.distance_field import compute_distance_field, rope_distance_field

FIELD = rope_distance_field()


def octile_3d(cells: np.ndarray, h: float) -> float:
    """Shortest 26-connected path on an empty grid: √3 per diagonal, √2 per face diagonal, 1 per axis step."""
    a, b, c = np.sort(np.abs(cells))
    return h * (np.sqrt(3) * a + np.sqrt(2) * (b - a) + (c - b))


def test_empty_grid_matches_the_closed_form() -> None:
    field = compute_distance_field((), (0.0, 0.0, 0.0), (-0.2, -0.1, -0.16), (0.2, 0.14, 0.2), 0.04, inflation=0.0)
    rng = np.random.default_rng(0)
    for _ in range(50):
        index = tuple(rng.integers(0, n) for n in field.shape)
        cells = np.asarray(index) - np.rint(-field.lower / field.resolution)
        np.testing.assert_allclose(field.values[index], octile_3d(cells, 0.04), rtol=1e-12, atol=1e-12)


def test_zero_at_the_goal_and_detours_behind_obstacles() -> None:
    goal = np.asarray(geometry.GOAL)
    assert FIELD(goal) == 0.0
    # in front of the front block, at half its height: the way goes over or around the block
    behind = np.array([0.0, 0.10, 0.24])
    euclid = np.linalg.norm(behind - goal)
    assert FIELD(behind) > euclid + 0.1
    # straight above the gap the way is straight down
    above = np.array([0.0, 0.35, 0.0])
    np.testing.assert_allclose(FIELD(above), 0.35 - goal[1], atol=1e-9)
    # never shorter than the straight line (the field is a path length)
    pts = np.random.default_rng(1).uniform(geometry.FIELD_LOWER, geometry.FIELD_UPPER, size=(2000, 3))
    free = ~np.any([np.all((pts > b.lower - 0.03) & (pts < b.upper + 0.03), axis=1) for b in geometry.OBSTACLES], axis=0)
    assert np.all(FIELD(pts[free]) >= np.linalg.norm(pts[free] - goal, axis=1) - FIELD.resolution)


def test_inside_obstacles_values_rise_from_the_nearest_free_side() -> None:
    """From the gap into the front block the value grows with the depth of the way in, without a jump at the
    wall; past the block's middle the nearest free side is the block's far face, whose path is longer."""
    block = geometry.OBSTACLES[0]
    wall = block.lower[2] - geometry.ROPE_RADIUS
    middle = block.centre[2]
    line = np.stack([np.zeros(100), np.full(100, 0.10), np.linspace(0.0, middle - 0.01, 100)], axis=1)
    values = FIELD(line)
    assert np.all(np.abs(np.diff(values)) <= np.sqrt(3) * np.diff(line[:, 2]) + 1e-12)  # Lipschitz, no jump
    assert np.all(np.diff(values[line[:, 2] > wall]) > 0)
    assert FIELD(np.array([0.0, 0.10, block.upper[2]])) > FIELD(np.array([0.0, 0.10, block.upper[2] + 0.05]))
    assert np.isfinite(FIELD.values).all()


def test_outside_the_grid_pays_the_distance_to_it() -> None:
    edge = np.array([0.0, geometry.FIELD_UPPER[1], 0.0])
    np.testing.assert_allclose(FIELD(edge + [0.0, 0.3, 0.0]), FIELD(edge) + 0.3, atol=1e-12)


@settings(max_examples=30, deadline=None)
@given(arrays(np.float64, (64, 3), elements=st.floats(-0.6, 0.6)))
def test_torch_matches_numpy(points: np.ndarray) -> None:
    expected = FIELD(points)
    got = FIELD.torch("cpu", torch.float64)(torch.as_tensor(points)).numpy()
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_interpolation_reproduces_node_values() -> None:
    rng = np.random.default_rng(2)
    index = np.stack([rng.integers(0, n, 200) for n in FIELD.shape], axis=1)
    nodes = FIELD.lower + FIELD.resolution * index
    np.testing.assert_allclose(FIELD(nodes), FIELD.values[tuple(index.T)], atol=1e-9)
