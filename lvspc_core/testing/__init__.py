"""The lvspc contract suite: plain ``check_*`` functions per component kind, and four ways to run them.

* from plain Python: ``check_plugin(spec_or_plugin, ...) -> list[CheckResult]``;
* in a plugin's pytest file: ``@parametrize_with_checks([...])``, one test per (component, check), with ids
  like ``cartpole-check_dynamics_finite``;
* ``lvspc check NAME...`` on installed plugins (the CLI calls :func:`check_registry`);
* before a run trains anything: ``run_quick_checks(pairing)`` runs the quick checks of its four components and
  raises :class:`ContractError` with the first failure.

Every check takes one :class:`Subject` and is registered for its kind with ``@check(kind)``
(:mod:`lvspc_core.testing.registry`).

The pytest plugin (:mod:`lvspc_core.testing.pytest_plugin`, entry point ``pytest11`` ``lvspc``) adds the
``lvspc_registry`` fixture for plugins that are not installed. Names are imported on first use so that pytest
loading the plugin in every session does not import torch and CasADi.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.testing.api import BoundCheck, check_plugin, parametrize_with_checks, plugin_registry
    from lvspc_core.testing.selection import check_env_has_renderer, check_pairing, check_registry, run_quick_checks
    from lvspc_core.testing.subject import Subject
    from lvspc_core.testing.suite import CheckResult, ContractError, checks_for, run_check, run_checks

_EXPORTS: dict[str, str] = {
    "BoundCheck": "api",
    "check_plugin": "api",
    "parametrize_with_checks": "api",
    "plugin_registry": "api",
    "check_env_has_renderer": "selection",
    "check_pairing": "selection",
    "check_registry": "selection",
    "run_quick_checks": "selection",
    "CheckResult": "suite",
    "ContractError": "suite",
    "Subject": "subject",
    "checks_for": "suite",
    "run_check": "suite",
    "run_checks": "suite",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        return getattr(importlib.import_module(f"lvspc_core.testing.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'lvspc_core.testing' has no attribute {name!r}")
