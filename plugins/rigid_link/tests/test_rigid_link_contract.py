"""The core's contract suite on the rigid-link model and its renderers, one pytest test per check."""

from __future__ import annotations

from lvspc_core.testing import BoundCheck, Subject, check_plugin, parametrize_with_checks

from lvspc_rigid_link import plugin
from lvspc_rigid_link.model import RIGID_LINK_MODEL

RENDERER_64, RENDERER_128, RENDERER_ARMLESS = plugin.lvspc_register_renderers()


@parametrize_with_checks([RIGID_LINK_MODEL, (RENDERER_64, RIGID_LINK_MODEL), (RENDERER_ARMLESS, RIGID_LINK_MODEL)])
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_plugin_registers_through_the_hooks() -> None:
    """The entry-point module registers the model and its three renderers, which find the model by name."""
    results = check_plugin(plugin, select="check_renderer_image_spec")
    assert sorted(r.component for r in results) == ["rigid_link_overhead128", "rigid_link_overhead64", "rigid_link_overhead64_armless"]
    assert not [r.line() for r in results if r.failed]
    assert RENDERER_128.camera == "rope/overhead128" and RENDERER_64.camera == "rope/overhead64"
    assert RENDERER_ARMLESS.camera == "rope/overhead64-armless"
