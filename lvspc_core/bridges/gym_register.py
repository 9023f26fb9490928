"""Importing this module registers every installed lvspc env (and its simple systems) with Gymnasium.

The one import in lvspc with a side effect, kept out of :mod:`lvspc_core.bridges.gym_export` so that importing
the bridge (the baseline harness does) discovers no plugins. It exists for Gymnasium 1.x's convention for
third-party envs: ``gymnasium.make("MODULE:ID")`` imports MODULE first, so a script that never imports lvspc
writes ``gymnasium.make("lvspc_core.bridges.gym_register:lvspc/tether-v2")``.
"""

from __future__ import annotations

from lvspc_core.bridges.gym_export import register_envs
from lvspc_core.contracts.registry import load_plugins

#: The Gymnasium ids this import added (none where they were registered already).
REGISTERED: list[str] = register_envs(load_plugins(strict=False))
