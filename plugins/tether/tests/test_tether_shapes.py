"""The shared planar geometry against independent references: dense sampling and MuJoCo's own distance."""

from __future__ import annotations

import mujoco
import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_tether import geometry as g
from lvspc_tether import mjcf, shapes

coord = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False)
point = st.tuples(coord, coord)


@settings(max_examples=200, deadline=None)
@given(p=point, a=point, b=point)
def test_point_segment_distance_matches_dense_sampling(p, a, b) -> None:
    p, a, b = (np.array(v, dtype=float) for v in (p, a, b))
    s = np.linspace(0.0, 1.0, 20001)[:, None]
    brute = np.min(np.linalg.norm(a + s * (b - a) - p, axis=1))
    got = shapes.point_segment_distance(p, a, b)
    # the sampled minimum overshoots by at most half a sample spacing; the 1e-12 regulariser that makes
    # a = b well defined moves the foot of the perpendicular by at most 1e-12 / |b - a| (a segment of 10 µm: 0.1 µm)
    length = np.linalg.norm(b - a)
    slack = 1e-9 + 1e-12 / max(length, 1e-6)
    assert brute - 0.5 * length / 20000 - slack <= got <= brute + slack


@settings(max_examples=50, deadline=None)
@given(p=point, a=point, b=point)
def test_numpy_and_torch_agree(p, a, b) -> None:
    arrays = [np.array(v, dtype=float) for v in (p, a, b)]
    tensors = [torch.tensor(v, dtype=torch.float64) for v in arrays]
    assert np.isclose(shapes.point_segment_distance(*arrays), shapes.point_segment_distance(*tensors).item())
    cart, mass = arrays[1], arrays[2]
    assert bool(shapes.pole_hits_target(cart, mass, arrays[0])) == bool(shapes.pole_hits_target(*tensors[1:], tensors[0]))


def test_batched_polyline_distance_is_the_minimum_over_segments() -> None:
    rng = np.random.default_rng(3)
    points = torch.tensor(rng.uniform(-1, 1, size=(4, 7, 6, 2)))
    centre = torch.tensor(rng.uniform(-1, 1, size=(4, 7, 2)))
    got = shapes.polyline_distance(points, centre)
    assert got.shape == (4, 7)
    for i in range(4):
        for j in range(7):
            each = [shapes.point_segment_distance(centre[i, j], points[i, j, s], points[i, j, s + 1]) for s in range(5)]
            assert torch.isclose(got[i, j], torch.stack(each).min())


def test_tether_touch_agrees_with_mujoco_geom_distance() -> None:
    """Random chain shapes: our capsule–disk test says 'touch' exactly when MuJoCo's distance is negative."""
    m = mjcf.build_model()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(7)
    target = m.geom("target").id
    tether = [m.geom(f"tether{i}").id for i in range(g.N_LINKS)]
    bodies = [m.body(mjcf.link_body(i)).id for i in range(g.N_LINKS)] + [m.body(mjcf.MASS_BODY).id]
    agree = touches = 0
    for _ in range(300):
        d.qpos[0] = rng.uniform(*g.SLIDER_RANGE)
        d.qpos[1:] = rng.normal(0.0, 0.5, size=g.N_LINKS)
        goal = np.array([rng.uniform(-1.2, 1.2), rng.uniform(-1.0, 0.0)])
        d.mocap_pos[0] = [goal[0], 0.0, goal[1]]  # in the tether's plane, so 3-D distance = planar distance
        mujoco.mj_forward(m, d)
        fromto = np.zeros(6)
        dist = min(mujoco.mj_geomDistance(m, d, gid, target, 1.0, fromto) for gid in tether)
        ours = bool(shapes.tether_hits_target(d.xpos[bodies][:, [0, 2]], goal, g.TARGET_RADIUS))
        if abs(dist) > 1e-6:  # exactly grazing pairs may go either way
            agree += ours == (dist < 0)
            touches += dist < 0
        else:
            agree += 1
    assert agree == 300
    assert 30 < touches < 270  # both outcomes were exercised


def test_goal_and_off_screen_edges() -> None:
    goal = np.array([0.2, -0.5])
    tol = g.TARGET_RADIUS + g.MASS_RADIUS
    assert shapes.goal_reached(goal + [tol - 1e-6, 0.0], goal)
    assert not shapes.goal_reached(goal + [0.0, tol + 1e-6], goal)
    inside = np.array([[g.VIEW_X[0] + 1e-6, g.VIEW_Y[1] - 1e-6], [0.0, 0.0]])
    outside = np.array([[g.VIEW_X[1] + 1e-6, 0.0], [0.0, g.VIEW_Y[0] - 1e-6]])
    assert not shapes.off_screen(inside).any()
    assert shapes.off_screen(outside).all()


def test_pole_stops_at_the_mass_surface() -> None:
    """A target just beyond the mass along the pole is not touched by it (that is the goal), one before is."""
    cart = np.array([0.0, 0.0])
    mass = np.array([0.0, -1.0])
    gap = g.TARGET_RADIUS + g.TETHER_RADIUS
    beyond = mass + [0.0, -(gap - g.MASS_RADIUS) - 0.01]  # target centre below the mass
    assert not shapes.pole_hits_target(cart, mass, beyond)
    assert shapes.goal_reached(mass, beyond)
    across = np.array([gap - 0.01, -0.5])  # beside the middle of the pole
    assert shapes.pole_hits_target(cart, mass, across)
    assert not shapes.pole_hits_target(cart, mass, across + [0.02, 0.0])
