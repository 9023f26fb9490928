"""lvspc-tether: the MuJoCo tethered-mass task and its cost for the cart-pole simple model.

The env is :class:`lvspc_tether.env.TetherEnv` (it imports MuJoCo), the cost
:class:`lvspc_tether.cost.CartpoleTetherCost`, the task's numbers :mod:`lvspc_tether.geometry`;
:mod:`lvspc_tether.plugin` registers them through the lvspc hooks. Importing the package imports no MuJoCo,
so that listing plugins does not load it.

``__all__`` is what other plugins may import: the task's numbers, its shape tests, its tasks and its costs
(the gusty cart-pole reuses all four), and its plugin module, whose env list the elastic pendulum's costs
follow.
"""

from lvspc_tether import cost, geometry, plugin, shapes, tasks

__all__ = ["cost", "geometry", "plugin", "shapes", "tasks"]
