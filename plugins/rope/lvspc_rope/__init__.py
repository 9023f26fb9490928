"""lvspc-rope: two KUKA iiwa arms moving a rope into a narrow gap (PyBullet).

Public to other plugins (a second rope model registers its costs for these envs): :data:`ENVS` (the registered
settings), :mod:`lvspc_rope.geometry` (the task's fixed geometry: the rope's length and radius among it),
:mod:`lvspc_rope.cost` (the task costs on two rope-end positions). Importing it imports no PyBullet.
"""

from lvspc_rope import cost, geometry
from lvspc_rope.cost import PaperRopeCost, RopeRigidLinkCost
from lvspc_rope.plugin import ENVS

__all__ = ["ENVS", "PaperRopeCost", "RopeRigidLinkCost", "cost", "geometry"]
