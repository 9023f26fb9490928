"""lvspc-rigid-link: the rope treated as a rigid link between two grippers.

Public to other plugins (the rope env builds its scene from them, and other rope models draw in it):
:mod:`lvspc_rigid_link.camera` (the overhead camera's pose and names), :mod:`lvspc_rigid_link.geometry` (the
fixed blocks and colours), :mod:`lvspc_rigid_link.model` (the model, its step bound and its samplers of links
over the workspace) and :mod:`lvspc_rigid_link.renderer` (the ray-cast scene; its ``rope_points`` hook draws
another curve between the grippers).
"""

from lvspc_rigid_link import camera, geometry, model, renderer
from lvspc_rigid_link.model import MAX_STEP, RIGID_LINK_MODEL
from lvspc_rigid_link.renderer import RigidLinkRenderer

__all__ = ["MAX_STEP", "RIGID_LINK_MODEL", "RigidLinkRenderer", "camera", "geometry", "model", "renderer"]
