"""pytest plugin (entry point ``pytest11`` ``lvspc``): an isolated plugin registry for untested-yet plugins.

A plugin author can test a plugin before (or without) installing it::

    def test_my_plugin_loads(lvspc_registry):
        registry = lvspc_registry(my_plugin_module)
        assert registry.names("model") == ["my_model"]

The registry sees only the objects given (no installed entry points) and loads them strictly: a misspelt hook
or an invalid spec raises :class:`~lvspc_core.contracts.registry.PluginLoadError` in the test.
"""

from __future__ import annotations

from collections.abc import Callable

import pytest

from lvspc_core.contracts.registry import Provider, Registry, load_plugins

RegistryFactory = Callable[..., Registry]


def _provider(plugin: object, index: int) -> Provider:
    label = getattr(plugin, "__name__", None) or f"{type(plugin).__name__}_{index}"
    return Provider(plugin=str(label), distribution=f"(test plugin {label})", version="0", entry_point="(fixture)")


@pytest.fixture
def lvspc_registry() -> RegistryFactory:
    """Factory: ``lvspc_registry(plugin, ...)`` → a Registry of just those plugin objects (modules or instances)."""

    def build(*plugins: object) -> Registry:
        return load_plugins(strict=True, entry_points=[], extra=[(p, _provider(p, i)) for i, p in enumerate(plugins)])

    return build
