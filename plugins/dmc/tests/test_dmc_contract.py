"""The core's contract suite on every registered DMC env (both tasks, every variant), the cart-pole model's
renderers and its cost on lvspc's variant, one pytest test per check."""

from __future__ import annotations

from lvspc_cartpole import CARTPOLE_MODEL
from lvspc_cartpole import plugin as cartpole_plugin
from lvspc_core.testing import BoundCheck, Subject, parametrize_with_checks

from lvspc_dmc import plugin

ENVS = plugin.lvspc_register_envs()
RENDERERS = plugin.lvspc_register_renderers()
COSTS = plugin.lvspc_register_costs()
BY_NAME = {spec.name: spec for spec in ENVS}


@parametrize_with_checks(
    [*ENVS, *((r, CARTPOLE_MODEL) for r in RENDERERS), *((c, CARTPOLE_MODEL, BY_NAME[c.env]) for c in COSTS)]
)
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_both_cartpole_tasks_are_registered_at_lvspcs_and_the_literatures_settings() -> None:
    shapes = {spec.name: (spec.image_spec.shape, spec.max_steps) for spec in ENVS}
    assert shapes == {
        "dmc_cartpole_swingup": ((3, 64, 64), 200),
        "dmc_cartpole_swingup_84": ((3, 84, 84), 1000),
        "dmc_cartpole_swingup_100": ((3, 100, 100), 1000),
        "dmc_cartpole_balance": ((3, 64, 64), 200),
        "dmc_cartpole_balance_84": ((3, 84, 84), 1000),
        "dmc_cartpole_balance_100": ((3, 100, 100), 1000),
    }
    assert {c.env for c in COSTS} == {"dmc_cartpole_swingup", "dmc_cartpole_balance"}


def test_every_env_has_a_renderer_of_its_camera_and_size(lvspc_registry) -> None:
    registry = lvspc_registry(plugin, cartpole_plugin)
    for spec in ENVS:
        assert any(r.camera == spec.camera and r.image_spec == spec.image_spec for r in RENDERERS), spec.name
    pairing = registry.pairing("cartpole", "dmc_cartpole_swingup")
    assert (pairing.renderer.name, pairing.cost.id) == ("dmc_cartpole_scene", f"{pairing.env.id}/cartpole")
