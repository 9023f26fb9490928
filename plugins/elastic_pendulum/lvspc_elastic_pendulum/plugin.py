"""Registers the elastic-pendulum model and its front-camera renderer through the lvspc hooks.

The renderer is the cart-pole's (:class:`lvspc_cartpole.CartPoleRenderer`): it draws cart, tether and mass
from the positions ``z[:3]`` alone, which both models share, straight or bent as a slack tether.
"""

from __future__ import annotations

from lvspc_cartpole import FRONT_CAMERA, FRONT_VIEW, CartPoleRenderer
from lvspc_core import hookimpl
from lvspc_core.contracts.specs import RendererSpec, SimpleModel

from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL


@hookimpl
def lvspc_register_models() -> list[SimpleModel]:
    return [ELASTIC_PENDULUM_MODEL]


@hookimpl
def lvspc_register_renderers() -> list[RendererSpec]:
    return [
        RendererSpec(
            name="elastic_pendulum_front",
            model=ELASTIC_PENDULUM_MODEL.name,
            camera=FRONT_CAMERA,
            image_spec=FRONT_VIEW.image_spec,
            factory=CartPoleRenderer,
            description=(
                "the cart-pole's 64x64 grayscale SDF rasteriser of the tether env's front view, drawing cart, "
                "tether (straight or bent) and mass from z[:3]"
            ),
        )
    ]
