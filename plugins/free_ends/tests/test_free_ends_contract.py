"""The core's contract suite on the free-ends model and its renderers, one pytest test per check."""

from __future__ import annotations

from lvspc_core.testing import BoundCheck, Subject, check_plugin, parametrize_with_checks

from lvspc_free_ends import FREE_ENDS_MODEL, plugin
from lvspc_rigid_link import camera

RENDERER_64, RENDERER_128, RENDERER_ARMLESS = plugin.lvspc_register_renderers()


@parametrize_with_checks([FREE_ENDS_MODEL, (RENDERER_64, FREE_ENDS_MODEL), (RENDERER_ARMLESS, FREE_ENDS_MODEL)])
def test_contract(subject: Subject, check: BoundCheck) -> None:
    check(subject)


def test_plugin_registers_through_the_hooks() -> None:
    """The entry-point module registers the model and one renderer per rope camera, which find the model by name."""
    results = check_plugin(plugin, select="check_renderer_image_spec")
    assert sorted(r.component for r in results) == ["free_ends_overhead128", "free_ends_overhead64", "free_ends_overhead64_armless"]
    assert not [r.line() for r in results if r.failed]
    assert (RENDERER_64.camera, RENDERER_128.camera, RENDERER_ARMLESS.camera) == (
        camera.camera_name(64),
        camera.camera_name(128),
        camera.camera_name(64, arms=False),
    )
