"""The core's contract suite on this plugin's env and cost, one pytest test per check.

The cost is for the ``cartpole`` model, which another plugin provides: it is looked up through the installed
plugins (as ``lvspc check`` does), never imported.
"""

from __future__ import annotations

import pytest

from lvspc_core.contracts.registry import load_plugins
from lvspc_core.testing import BoundCheck, Subject, check_plugin, parametrize_with_checks

from lvspc_tether import geometry as g
from lvspc_tether import plugin

ENVS = plugin.lvspc_register_envs()
COSTS = plugin.lvspc_register_costs()
ENV_BY_ID = {env.id: env for env in ENVS}
_INSTALLED = load_plugins()
CARTPOLE = _INSTALLED.model("cartpole") if "cartpole" in _INSTALLED.names("model") else None


@parametrize_with_checks(ENVS)
def test_env_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


@pytest.mark.skipif(CARTPOLE is None, reason="the cost's model 'cartpole' (lvspc-cartpole) is not installed")
@parametrize_with_checks([(cost, CARTPOLE, ENV_BY_ID[cost.env_id]) for cost in COSTS] if CARTPOLE is not None else [])
def test_cost_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_plugin_registers_through_the_hooks() -> None:
    """The entry-point module registers the three envs (current and previous version) and, for each version, the
    designed and the paper's cartpole cost."""
    results = check_plugin(plugin, registry=_INSTALLED, select="check_env_test_tasks")
    assert [r.component for r in results] == [name for name in ("tether", "tether_heavy", "tether_runon") for _ in "vv"]
    assert [e.id for e in ENVS] == [
        "tether-v2", "tether-v1", "tether_heavy-v1", "tether_heavy-v0", "tether_runon-v1", "tether_runon-v0"
    ]
    assert [e.factory().model.opt.timestep for e in ENVS[:2]] == [g.TIMESTEP, g.TIMESTEP_V1]
    assert not [r.line() for r in results if r.failed]
    assert [(c.id, c.model, c.beta_max) for c in COSTS] == [
        (f"{env.id}/{name}", "cartpole", 2.0) for env in ENVS for name in ("cartpole", "cartpole_paper")
    ]
