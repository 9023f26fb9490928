"""The core's contract suite on every registered DMC env (both tasks, both sizes), one pytest test per check."""

from __future__ import annotations

from lvspc_core.testing import BoundCheck, Subject, parametrize_with_checks

from lvspc_dmc import plugin

ENVS = plugin.lvspc_register_envs()


@parametrize_with_checks(ENVS)
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_both_cartpole_tasks_are_registered_at_lvspcs_and_curls_size() -> None:
    sizes = {spec.name: (spec.image_spec.height, spec.image_spec.width, spec.image_spec.channels) for spec in ENVS}
    assert sizes == {
        "dmc_cartpole_swingup": (64, 64, 3),
        "dmc_cartpole_swingup_84": (84, 84, 3),
        "dmc_cartpole_balance": (64, 64, 3),
        "dmc_cartpole_balance_84": (84, 84, 3),
        "dmc_cartpole_swingup_100": (100, 100, 3),
        "dmc_cartpole_balance_100": (100, 100, 3),
    }
    assert {spec.max_steps for spec in ENVS} == {1000}
