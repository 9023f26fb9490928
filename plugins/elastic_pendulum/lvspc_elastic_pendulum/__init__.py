"""lvspc-elastic-pendulum: a second simple model of the tethered mass, a cart and a mass on a one-sided spring.

``z = [p_x_cart, p_x_mass, p_y_mass, v_x_cart, v_x_mass, v_y_mass]``, ``y = z[:3]`` as the cart-pole's, so
``lvspc select --env tether`` compares the two like for like (:mod:`lvspc_elastic_pendulum.dynamics`,
:mod:`lvspc_elastic_pendulum.model`). :mod:`lvspc_elastic_pendulum.plugin` registers the model, the cart-pole's
renderer for it and its tether task costs.

``__all__`` is what other plugins may import.
"""

from lvspc_elastic_pendulum import dynamics, plugin
from lvspc_elastic_pendulum.model import ELASTIC_PENDULUM_MODEL, make_model

__all__ = ["ELASTIC_PENDULUM_MODEL", "dynamics", "make_model", "plugin"]
