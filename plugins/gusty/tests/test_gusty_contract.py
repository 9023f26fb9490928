"""The core's contract suite on this plugin's env and cost, one pytest test per check."""

from __future__ import annotations

from lvspc_cartpole import CARTPOLE_MODEL
from lvspc_core.testing import BoundCheck, Subject, parametrize_with_checks

from lvspc_gusty import plugin

ENV = plugin.lvspc_register_envs()[0]
COST = plugin.lvspc_register_costs()[0]


@parametrize_with_checks([ENV, (COST, CARTPOLE_MODEL, ENV)])
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)
