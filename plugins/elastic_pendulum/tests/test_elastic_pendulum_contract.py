"""The core's contract suite on this plugin's model and renderer, one pytest test per check."""

from __future__ import annotations

from lvspc_core.contracts.specs import RendererSpec
from lvspc_core.testing import BoundCheck, Subject, check_plugin, parametrize_with_checks

from lvspc_elastic_pendulum import plugin
from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL

RENDERER: RendererSpec = plugin.lvspc_register_renderers()[0]


@parametrize_with_checks([ELASTIC_PENDULUM_MODEL, (RENDERER, ELASTIC_PENDULUM_MODEL)])
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_plugin_registers_through_the_hooks() -> None:
    """The plugin module (what its entry point loads) registers a renderer that finds its model by name."""
    results = check_plugin(plugin, select="check_renderer_image_spec")
    assert [r.component for r in results] == ["elastic_pendulum_front"]
    assert not [r.line() for r in results if r.failed]
