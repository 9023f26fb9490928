"""The core's contract suite on the rope env and its cost, one pytest test per check.

The cost is for the ``rigid_link`` model, which another plugin provides: it is looked up through the installed
plugins (as ``lvspc check`` does), never imported.
"""

from __future__ import annotations

import pytest
import torch

from lvspc_core.contracts.registry import load_plugins
from lvspc_core.testing import BoundCheck, Subject, parametrize_with_checks

from lvspc_rope import geometry, plugin

ENV, ENV_128, ENV_ARMLESS, ENV_DEEP = plugin.lvspc_register_envs()
COSTS = {cost.id: cost for cost in plugin.lvspc_register_costs()}
COST, COST_128, COST_ARMLESS, COST_DEEP = (COSTS[f"{env}-v0/{plugin.MODEL}"] for env in plugin.ENVS)
PAPER_COST = COSTS[f"rope-v0/{plugin.PAPER_COST}"]
_INSTALLED = load_plugins()
RIGID_LINK = _INSTALLED.model("rigid_link") if "rigid_link" in _INSTALLED.names("model") else None


@parametrize_with_checks([ENV])
def test_env_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


@pytest.mark.skipif(RIGID_LINK is None, reason="the cost's model 'rigid_link' (lvspc-rigid-link) is not installed")
@parametrize_with_checks([(COST, RIGID_LINK, ENV), (PAPER_COST, RIGID_LINK, ENV)] if RIGID_LINK is not None else [])
def test_cost_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_every_view_is_registered_alike() -> None:
    assert (ENV.name, ENV.camera, ENV.image_spec.shape) == ("rope", "rope/overhead64", (4, 64, 64))
    assert (ENV_ARMLESS.name, ENV_ARMLESS.camera, ENV_ARMLESS.image_spec) == ("rope_armless", "rope/overhead64-armless", ENV.image_spec)
    assert COST_ARMLESS.id == "rope_armless-v0/rigid_link" and COST_ARMLESS.beta_max == COST.beta_max
    assert (ENV_128.name, ENV_128.camera, ENV_128.image_spec.shape) == ("rope128", "rope/overhead128", (4, 128, 128))
    assert ENV.image_spec.streams == (3, 1) and ENV.image_spec.stream_names == ("rgb", "depth")
    assert (COST.id, COST_128.id) == ("rope-v0/rigid_link", "rope128-v0/rigid_link")
    assert sorted(COSTS) == sorted(f"{env}-v0/{name}" for env in plugin.ENVS for name in ("rigid_link", "rigid_link_paper"))
    assert COST.beta_max == COST_128.beta_max == 30.0  # the paper's 1000 rescaled to metres (lvspc_rope/cost.py)
    assert (ENV_DEEP.name, ENV_DEEP.camera, COST_DEEP.id) == ("rope_armless_deep", ENV_ARMLESS.camera, "rope_armless_deep-v0/rigid_link")


def test_the_deep_variant_moves_the_goal_and_nothing_else() -> None:
    """Its tasks are the armless view's with the goal below the protrusions, and its cost aims there."""
    armless, deep = ENV_ARMLESS.factory(), ENV_DEEP.factory()
    try:
        assert (deep.goal, deep.goal_radius) == (geometry.DEEP_GOAL, geometry.DEEP_GOAL_RADIUS)
        assert deep.goal[1] + deep.goal_radius < min(b.centre[1] - b.half_extents[1] for b in geometry.OBSTACLES if b.snag)
        for a, d in zip(armless.test_tasks(), deep.test_tasks(), strict=True):
            assert {**a, "goal": d["goal"], "goal_radius": d["goal_radius"]} == d
            assert d["goal"] == list(geometry.DEEP_GOAL)
        cost = COST_DEEP.factory(deep.test_tasks()[0], torch.device("cpu"), torch.float32)
        assert cost.goal.tolist() == pytest.approx(list(geometry.DEEP_GOAL)) and cost.radius == geometry.DEEP_GOAL_RADIUS
    finally:
        armless.close()
        deep.close()


@pytest.mark.skipif(RIGID_LINK is None, reason="lvspc-rigid-link is not installed")
def test_installed_pairs_wire() -> None:
    for env in plugin.ENVS:
        pairing = _INSTALLED.pairing("rigid_link", env)
        assert pairing.renderer.camera == pairing.env.camera
