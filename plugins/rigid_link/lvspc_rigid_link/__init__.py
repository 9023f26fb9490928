"""lvspc-rigid-link: the rope treated as a rigid link between two grippers.

Public to other plugins (the rope env builds its scene from them): :mod:`lvspc_rigid_link.camera` (the
overhead camera's pose and names), :mod:`lvspc_rigid_link.geometry` (the fixed blocks and colours), the model
and its step bound.
"""

from lvspc_rigid_link import camera, geometry
from lvspc_rigid_link.model import MAX_STEP, RIGID_LINK_MODEL

__all__ = ["MAX_STEP", "RIGID_LINK_MODEL", "camera", "geometry"]
