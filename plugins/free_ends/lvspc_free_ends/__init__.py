"""lvspc-free-ends: a rope held by two grippers whose ends each follow their gripper, at no fixed distance.

A second simple model for the rope env beside the rigid link: the same state (the two ends), the rope drawn
hanging between them at its own length (:mod:`lvspc_free_ends.curve`).
"""

from lvspc_free_ends import curve
from lvspc_free_ends.model import FREE_ENDS_MODEL

__all__ = ["FREE_ENDS_MODEL", "curve"]
