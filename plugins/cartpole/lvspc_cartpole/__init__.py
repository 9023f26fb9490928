"""lvspc-cartpole: the cart-pole simple model of the tethered-mass experiment and its renderer.

The model follows the paper's definition, z = [p_x_cart, p_x_mass, p_y_mass, ṗ_x_cart, θ̇] with
y = z[:3] (:mod:`lvspc_cartpole.dynamics`, :mod:`lvspc_cartpole.model`); the renderer
(:mod:`lvspc_cartpole.renderer`) draws it from the tether env's front camera (:mod:`lvspc_cartpole.camera`)
with domain randomization. :mod:`lvspc_cartpole.plugin` registers both through the lvspc hooks.

``__all__`` is what other plugins may import (the envs that pair with the model: the camera, the dynamics,
the renderer's appearance keys, and the samplers another model of the same scene reuses).
"""

from lvspc_cartpole import plugin, sampling
from lvspc_cartpole.camera import FRONT_CAMERA, FRONT_VIEW, FrontView
from lvspc_cartpole.dynamics import CONTROL_NAMES, DT, FORCE_SCALE, GRAVITY, RAIL_Y, cartpole_dynamics, smooth_max
from lvspc_cartpole.model import CARTPOLE_MODEL, make_model
from lvspc_cartpole.renderer import FLOAT_KEYS, AppearanceRanges, CartPoleRenderer
from lvspc_cartpole.sampling import states_from_angles

__all__ = [
    "CARTPOLE_MODEL",
    "CONTROL_NAMES",
    "DT",
    "FLOAT_KEYS",
    "FORCE_SCALE",
    "FRONT_CAMERA",
    "FRONT_VIEW",
    "GRAVITY",
    "RAIL_Y",
    "AppearanceRanges",
    "CartPoleRenderer",
    "FrontView",
    "cartpole_dynamics",
    "make_model",
    "plugin",
    "sampling",
    "smooth_max",
    "states_from_angles",
]
