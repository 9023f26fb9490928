"""The tether costs on hand-made elastic-pendulum states, and their registration for every tether env."""

from __future__ import annotations

import math

import pytest
import torch
from lvspc_core.contracts.registry import load_plugins
from lvspc_tether import geometry
from lvspc_tether.tasks import Task

from lvspc_elastic_pendulum.cost import ElasticPaperTetherCost, ElasticTetherCost

TASK = Task(goal=(0.6, -0.5))


def hanging(angle: float, distance: float, x_cart: float = -0.3) -> list[float]:
    """A resting state with the mass ``distance`` from the pivot at ``angle`` from the downward vertical."""
    return [x_cart, x_cart + distance * math.sin(angle), -distance * math.cos(angle), 0.0, 0.0, 0.0]


def terms(cost: ElasticTetherCost, *states: list[float]) -> dict[str, list[float]]:
    found = cost.task_terms(torch.tensor([states], dtype=torch.float64))
    return {name: values[0].tolist() for name, values in {**found.gated, **found.ungated}.items()}


def test_a_slack_state_pays_slack_and_a_taut_one_does_not() -> None:
    """Slack is the spring's own state: the mass nearer the pivot than the 1 m rest length."""
    cost = ElasticTetherCost(TASK)
    found = terms(cost, hanging(0.2, 0.8), hanging(0.2, 1.0004), hanging(0.2, 0.999))
    assert found["slack"] == [geometry.SLACK_WEIGHT, 0.0, geometry.SLACK_WEIGHT]


def test_a_touching_state_pays_collision_from_then_on() -> None:
    """The tether from the pivot at (−0.3, 0) through the mass passes the target at (0.6, −0.5): 10 per step
    from the touch on (the designed cost's memory); clear of it, nothing."""
    cost = ElasticTetherCost(TASK)
    through_target = math.atan2(0.6 + 0.3, 0.5)  # the tether's angle from the downward vertical to the target
    clear, touching = hanging(-0.5, 1.0), hanging(through_target, 1.2)
    assert terms(cost, clear, touching, clear)["collision"] == [0.0, geometry.COLLISION_WEIGHT, geometry.COLLISION_WEIGHT]


def test_the_paper_cost_has_no_slack_term_and_a_per_step_collision() -> None:
    cost = ElasticPaperTetherCost(TASK)
    through_target = math.atan2(0.6 + 0.3, 0.5)
    found = terms(cost, hanging(-0.5, 0.8), hanging(through_target, 1.2), hanging(-0.5, 0.8))
    assert "slack" not in found
    assert found["collision"] == [0.0, geometry.COLLISION_WEIGHT, 0.0]


def test_costs_refuse_cart_pole_states() -> None:
    with pytest.raises(ValueError, match="6 entries"):
        ElasticTetherCost(TASK).task_terms(torch.zeros(1, 3, 5))


def test_the_goal_state_reaches_the_goal_clear_of_the_target() -> None:
    cost = ElasticTetherCost(TASK)
    z = cost.goal_state()
    assert z.shape == (6,) and bool(cost.reached(z[None, None])[0, 0]) and not bool(cost.collides(z[None, None])[0, 0])


def test_both_costs_are_registered_for_every_tether_env_version() -> None:
    registry = load_plugins(strict=True)
    for env in ("tether-v2", "tether-v1", "tether_heavy-v1", "tether_heavy-v0", "tether_runon-v1", "tether_runon-v0"):
        designed = registry.pairing("elastic_pendulum", env).cost
        paper = registry.pairing("elastic_pendulum", env, cost="elastic_pendulum_paper").cost
        cartpole = registry.pairing("cartpole", env).cost
        assert designed.id == f"{env}/elastic_pendulum" and paper.id == f"{env}/elastic_pendulum_paper"
        assert (designed.temperature, designed.beta_max) == (cartpole.temperature, cartpole.beta_max)
        assert designed.sigma_entries == (0, 1, 2) and paper.sigma_entries is None
