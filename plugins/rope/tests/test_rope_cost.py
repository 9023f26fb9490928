"""The rope/rigid-link cost: the slab collision test against a dense point-sampling reference, the distance
term against the numpy field, δ_g, and the three terms' weights."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lvspc_core.control.cost import PlanningCost
from lvspc_rope import geometry
from lvspc_rope.collision import box_bounds, segment_box_hits
from lvspc_rope.cost import COLLISION_WEIGHT, PAPER_BETA_MAX, PaperRopeCost, RopeRigidLinkCost
from lvspc_rope.distance_field import rope_distance_field
from lvspc_rope.env import make_task

TASK = make_task(np.array([-0.23, 0.3, 0.25]), np.array([0.23, 0.3, 0.25]))
COST = PlanningCost(RopeRigidLinkCost(TASK, torch.device("cpu"), torch.float64), None)  # as registered: every σ entry
PAPER = PlanningCost(PaperRopeCost(TASK, torch.device("cpu"), torch.float64), None)
LOWER, UPPER = box_bounds(geometry.OBSTACLES, 0.0, dtype=torch.float64)


def sampled_hits(p0: np.ndarray, p1: np.ndarray) -> np.ndarray:
    """Reference: does any of 4001 points along the segment lie inside box i?"""
    s = np.linspace(0.0, 1.0, 4001)[:, None]
    pts = p0 + s * (p1 - p0)
    return np.array([np.any(np.all((pts >= b.lower) & (pts <= b.upper), axis=1)) for b in geometry.OBSTACLES])


@settings(max_examples=200, deadline=None)
@given(arrays(np.float64, (6,), elements=st.floats(-0.3, 0.3)))
@example(np.array([0.08, 0.08, 0.0, 0.08, 0.08, 0.08]))  # found by hypothesis: a segment lying on a box face
def test_segment_box_test_matches_point_sampling(z: np.ndarray) -> None:
    p0, p1 = z[:3] + [0.0, 0.12, 0.0], z[3:] + [0.0, 0.12, 0.0]
    got = segment_box_hits(torch.tensor(p0), torch.tensor(p1), LOWER, UPPER).numpy()
    expected = sampled_hits(p0, p1)
    # sampling can only miss grazing hits: there the segment passes within one sample spacing of the box
    assert np.all(got >= expected)
    s = np.linspace(0.0, 1.0, 4001)[:, None]
    pts = p0 + s * (p1 - p0)
    spacing = np.linalg.norm(p1 - p0) / 4000 + 1e-12
    for i in np.nonzero(got & ~expected)[0]:
        lo, hi = LOWER[i].numpy(), UPPER[i].numpy()
        gap = np.linalg.norm(np.maximum(np.maximum(lo - pts, pts - hi), 0.0), axis=1).min()
        assert gap <= spacing


def test_terms_on_known_links() -> None:
    goal = np.asarray(geometry.GOAL)
    inside_gap = np.concatenate([goal - [0.23, 0, 0], goal + [0.23, 0, 0]])
    through_block = np.array([-0.23, 0.1, 0.1, 0.23, 0.1, 0.1])  # along x through the front block
    above = np.array([-0.23, 0.35, 0.25, 0.23, 0.35, 0.25])
    z = torch.tensor(np.stack([inside_gap, through_block, above]))[:, None, :]
    sigma = torch.full_like(z, 0.01)
    terms = COST.terms(z, sigma, torch.zeros_like(z), beta=1000.0)
    np.testing.assert_allclose(terms["collision"][:, 0].numpy(), [0.0, COLLISION_WEIGHT, 0.0])
    np.testing.assert_allclose(terms["uncertainty"][:, 0].numpy(), 1000.0 * np.sqrt(6) * 0.01, rtol=1e-12)
    field = rope_distance_field()
    centres = 0.5 * (z[:, 0, :3] + z[:, 0, 3:]).numpy()
    np.testing.assert_allclose(terms["goal"][:, 0].numpy(), field(centres), rtol=1e-12)
    assert bool(COST.reached(torch.tensor(inside_gap))) and not bool(COST.reached(torch.tensor(above)))


def test_link_touching_the_table_collides() -> None:
    cost = PlanningCost(RopeRigidLinkCost(TASK, torch.device("cpu"), torch.float64), None)
    low = torch.tensor([[[-0.23, 0.005, 0.3, 0.23, 0.005, 0.3]]], dtype=torch.float64)
    assert float(cost.terms(low, torch.zeros_like(low), torch.zeros_like(low), 0.0)["collision"]) == COLLISION_WEIGHT


def test_goal_memory_switches_off_the_distance_after_a_visit() -> None:
    away = torch.tensor([-0.23, 0.35, 0.25, 0.23, 0.35, 0.25], dtype=torch.float64)
    traj = away.repeat(1, 5, 1)
    traj[0, 2] = COST.goal_state()
    goal = COST.terms(traj, torch.zeros_like(traj), torch.zeros_like(traj), 0.0)["goal"][0]
    assert goal[0] == goal[1] > 0 and goal[2] == 0 and goal[3] == goal[4] == 0


def test_the_collision_check_uses_the_obstacles_the_task_names() -> None:
    # a link along x at z = 8 mm, at the protrusions' height: clear of the task's 2 cm protrusions (inflated by
    # the rope's radius they start at z = 10 mm), inside the 3 cm ones (from 0 mm)
    deep = geometry.obstacles(protrusion_depth=0.03)
    link = torch.tensor([[-0.2, 0.18, 0.008, 0.2, 0.18, 0.008]], dtype=torch.float64)
    zero = torch.zeros(1, 6, dtype=torch.float64)
    for obstacles, expected in ((geometry.OBSTACLES, 0.0), (deep, COLLISION_WEIGHT)):
        task = make_task(np.array([-0.23, 0.3, 0.25]), np.array([0.23, 0.3, 0.25]), obstacles=obstacles)
        cost = PlanningCost(RopeRigidLinkCost(task, torch.device("cpu"), torch.float64), None)
        assert float(cost.terms(link, zero, zero, 0.0)["collision"][0]) == expected


def test_the_paper_cost_has_no_goal_memory_and_the_same_terms() -> None:
    """distToGoal + β·σᶻ + 100·checkCollision at every step: after a visit the distance still counts."""
    away = torch.tensor([-0.23, 0.35, 0.25, 0.23, 0.35, 0.25], dtype=torch.float64)
    traj = away.repeat(1, 4, 1)
    traj[0, 1] = COST.goal_state()
    sigma = torch.full_like(traj, 0.01)
    paper = PAPER.terms(traj, sigma, torch.zeros_like(traj), 2.0)
    designed = COST.terms(traj, sigma, torch.zeros_like(traj), 2.0)
    assert list(paper) == ["uncertainty", "goal", "collision"]
    d_away = float(designed["goal"][0, 0])
    np.testing.assert_allclose(paper["goal"][0].numpy(), [d_away, float(designed["goal"][0, 1]), d_away, d_away], rtol=1e-12)
    np.testing.assert_allclose(designed["goal"][0, 2:].numpy(), [0.0, 0.0])
    torch.testing.assert_close(paper["uncertainty"], designed["uncertainty"], rtol=0, atol=0)
    torch.testing.assert_close(paper["collision"], designed["collision"], rtol=0, atol=0)


def test_the_paper_cost_is_registered_with_the_papers_beta() -> None:
    from lvspc_rope import plugin

    specs = {spec.id: spec for spec in plugin.lvspc_register_costs()}
    assert specs["rope-v0/rigid_link_paper"].beta_max == PAPER_BETA_MAX == 1000.0
    assert specs["rope-v0/rigid_link"].beta_max == 30.0
