"""The free ends' costs are the rope env's, registered for every rope env with the rigid link's MPPI settings, and
on hand-made states they see the ends' midpoint and the straight segment between the ends, not the sag."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lvspc_core.contracts.registry import load_plugins
from lvspc_free_ends.curve import hanging_curve
from lvspc_rope import ENVS, PaperRopeCost, RopeRigidLinkCost, geometry


@pytest.fixture(scope="module")
def registry():
    return load_plugins(strict=True)


@pytest.mark.parametrize("env", sorted(ENVS))
def test_every_rope_env_has_both_costs_with_the_rigid_links_settings(registry, env: str) -> None:
    for mine, theirs, factory in (("free_ends", "rigid_link", RopeRigidLinkCost), ("free_ends_paper", "rigid_link_paper", PaperRopeCost)):
        cost = registry.pairing("free_ends", env, cost=mine).cost
        rigid = registry.pairing("rigid_link", env, cost=theirs).cost
        assert cost.factory is factory and cost.env == rigid.env
        assert (cost.beta_max, cost.temperature) == (rigid.beta_max, rigid.temperature)
    default = registry.pairing("free_ends", env).cost  # the designed one, filed as <env>/free_ends
    assert default.factory is RopeRigidLinkCost and default.id == f"{registry.env(env).id}/free_ends"


def ends(*points: tuple[float, float, float]) -> torch.Tensor:
    return torch.tensor([coordinate for point in points for coordinate in point], dtype=torch.float64)[None, None]


@pytest.fixture(scope="module")
def cost(registry):
    return registry.pairing("free_ends", "rope").cost.factory({}, torch.device("cpu"), torch.float64)


def test_a_rope_held_across_the_goal_has_reached_it_without_collision(cost) -> None:
    gx, gy, gz = geometry.GOAL
    z = ends((gx - 0.23, gy, gz), (gx + 0.23, gy, gz))
    assert bool(cost.reached(z).all())
    assert float(cost.distance(z)) < 0.02
    assert float(cost.collision(z)) == 0.0


def test_the_centre_is_the_midpoint_of_the_ends(cost) -> None:
    """Moving one end moves the centre by half: the goal term is the field at the midpoint, not at an end."""
    gx, gy, gz = geometry.GOAL
    z = ends((gx - 0.40, gy + 0.20, gz), (gx, gy + 0.20, gz))  # midpoint 0.2 m off in x and y
    assert not bool(cost.reached(z).all())
    assert float(cost.distance(z)) == pytest.approx(float(cost.field(torch.tensor([gx - 0.20, gy + 0.20, gz], dtype=torch.float64))))


def test_a_segment_through_a_block_or_the_table_collides(cost) -> None:
    through_block = ends((-0.2, 0.1, 0.10), (0.2, 0.1, 0.10))
    on_table = ends((-0.2, 0.005, 0.3), (0.2, 0.005, 0.3))
    assert float(cost.collision(through_block)) == 100.0
    assert float(cost.collision(on_table)) == 100.0


def test_the_cost_cannot_see_a_slack_rope_sagging_onto_a_protrusion(cost) -> None:
    """The limitation the model comes with: ends 0.2 m above the front protrusion, half the rope's length apart;
    the segment between them is clear, while the hanging rope passes through the protrusion."""
    protrusion = next(box for box in geometry.OBSTACLES if box.name == "front_protrusion")
    x, _, z_face = protrusion.centre
    left, right = (x - 0.125, 0.38, z_face), (x + 0.125, 0.38, z_face)
    assert float(cost.collision(ends(left, right))) == 0.0
    rope = hanging_curve(torch.tensor([left]), torch.tensor([right]), geometry.ROPE_LENGTH, 201)[0].numpy()
    inside = np.all((rope >= protrusion.lower - geometry.ROPE_RADIUS) & (rope <= protrusion.upper + geometry.ROPE_RADIUS), axis=1)
    assert inside.any()
