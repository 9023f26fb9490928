"""The lvspc hooks of lvspc-rigid-link: the rigid-link model and its overhead RGBD renderers (64² and 128²,
and 64² without the arm capsules).

The renderers' camera names are those of the rope env's cameras, so the registry pairs ``rigid_link`` with
``rope`` (64×64), ``rope128`` (128×128) and ``rope_armless`` (64×64, arms hidden). The task cost for the
pair lives in the rope env plugin.
"""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import ImageSpec, RendererSpec, SimpleModel
from lvspc_rigid_link import camera
from lvspc_rigid_link.model import RIGID_LINK_MODEL
from lvspc_rigid_link.renderer import RigidLinkRenderer

#: (resolution, arms drawn) of each renderer
VIEWS: tuple[tuple[int, bool], ...] = ((64, True), (128, True), (64, False))


@hookimpl
def lvspc_register_models() -> list[SimpleModel]:
    return [RIGID_LINK_MODEL]


def _renderer_spec(resolution: int, arms: bool) -> RendererSpec:
    return RendererSpec(
        name=f"rigid_link_overhead{resolution}" + ("" if arms else "_armless"),
        model=RIGID_LINK_MODEL.name,
        camera=camera.camera_name(resolution, arms),
        image_spec=ImageSpec(resolution, resolution, streams=(3, 1), stream_names=("rgb", "depth")),
        factory=lambda: RigidLinkRenderer(resolution, arms=arms),
        description=f"ray-cast RGBD {resolution}x{resolution}: link, 1-3 randomized blocks and protrusions"
        + (", arm capsules" if arms else ", no arms"),
    )


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    return [_renderer_spec(r, arms) for r, arms in VIEWS]
