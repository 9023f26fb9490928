"""Registers the cart-pole model and its front-camera renderer through the lvspc hooks."""

from __future__ import annotations

from lvspc_core import hookimpl
from lvspc_core.contracts.specs import RendererSpec, SimpleModel

from lvspc_cartpole.camera import FRONT_CAMERA, FRONT_VIEW
from lvspc_cartpole.model import CARTPOLE_MODEL
from lvspc_cartpole.renderer import CartPoleRenderer


@hookimpl
def lvspc_register_models() -> list[SimpleModel]:
    return [CARTPOLE_MODEL]


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    return [
        RendererSpec(
            name="cartpole_front",
            model=CARTPOLE_MODEL.name,
            camera=FRONT_CAMERA,
            image_spec=FRONT_VIEW.image_spec,
            factory=CartPoleRenderer,
            description=(
                "64x64 grayscale SDF rasteriser (torch, CPU) of the tether env's front view; randomizes cart, "
                "pole and mass sizes, intensities, background, noise and 0-2 distractor disks/boxes"
            ),
        )
    ]
