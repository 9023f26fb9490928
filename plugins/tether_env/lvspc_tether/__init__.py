"""lvspc-tether: the MuJoCo tethered-mass task and its cost for the cart-pole simple model.

The env is :class:`lvspc_tether.env.TetherEnv` (it imports MuJoCo), the cost
:class:`lvspc_tether.costs.CartpoleTetherCost`, the task's numbers :mod:`lvspc_tether.geometry`;
:mod:`lvspc_tether.plugin` registers them through the lvspc hooks. Importing the package imports none of
them, so that listing plugins does not load MuJoCo.
"""
