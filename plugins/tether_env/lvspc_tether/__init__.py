"""lvspc-tether: the MuJoCo tethered-mass task and its cost for the cart-pole simple model."""

from lvspc_tether.costs import CartpoleTetherCost, env_cost
from lvspc_tether.env import TRUE_STATE_LAYOUT, TetherEnv, unpack_true_state
from lvspc_tether.tasks import Task

__all__ = ["CartpoleTetherCost", "TRUE_STATE_LAYOUT", "Task", "TetherEnv", "env_cost", "unpack_true_state"]
