"""lvspc-cartpole: the cart-pole simple model of the tethered-mass experiment and its renderer.

The model follows the paper's definition, z = [p_x_cart, p_x_mass, p_y_mass, ṗ_x_cart, θ̇] with
y = z[:3] (:mod:`lvspc_cartpole.dynamics`, :mod:`lvspc_cartpole.model`); the renderer
(:mod:`lvspc_cartpole.renderer`) draws it from the tether env's front camera (:mod:`lvspc_cartpole.camera`)
with domain randomization. :mod:`lvspc_cartpole.plugin` registers both through the lvspc hooks.
"""

from lvspc_cartpole.camera import FRONT_CAMERA, FRONT_VIEW, FrontView
from lvspc_cartpole.model import CARTPOLE_MODEL, make_model
from lvspc_cartpole.renderer import AppearanceRanges, CartPoleRenderer

__all__ = [
    "CARTPOLE_MODEL",
    "FRONT_CAMERA",
    "FRONT_VIEW",
    "AppearanceRanges",
    "CartPoleRenderer",
    "FrontView",
    "make_model",
]
