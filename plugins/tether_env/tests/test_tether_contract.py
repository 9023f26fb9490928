"""The core's contract suite on this plugin's env and cost, one pytest test per check.

The cost is for the ``cartpole`` model, which another plugin provides: it is looked up through the installed
plugins (as ``lvspc check`` does), never imported.
"""

from __future__ import annotations

import pytest

from lvspc_core.plugins import load_plugins
from lvspc_core.testing import BoundCheck, Subject, check_plugin, parametrize_with_checks

from lvspc_tether import plugin

ENV = plugin.lvspc_register_envs()[0]
COST = plugin.lvspc_register_costs()[0]
_INSTALLED = load_plugins()
CARTPOLE = _INSTALLED.model("cartpole") if "cartpole" in _INSTALLED.names("model") else None


@parametrize_with_checks([ENV])
def test_env_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


@pytest.mark.skipif(CARTPOLE is None, reason="the cost's model 'cartpole' (lvspc-cartpole) is not installed")
@parametrize_with_checks([(COST, CARTPOLE, ENV)] if CARTPOLE is not None else [])
def test_cost_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_plugin_registers_through_the_hooks() -> None:
    """The entry-point module registers exactly the env and the tether/cartpole cost."""
    results = check_plugin(plugin, registry=_INSTALLED, select="check_env_test_tasks")
    assert [r.component for r in results] == ["tether"]
    assert not [r.line() for r in results if r.failed]
    assert (COST.env, COST.model, COST.beta_max) == ("tether", "cartpole", 2.0)
