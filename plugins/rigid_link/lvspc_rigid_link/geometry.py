"""The rope task's fixed scene, as the rope env builds it and this plugin's renderer draws it around.

One definition for both plugins: lvspc-rope imports these numbers (and :mod:`lvspc_rigid_link.camera`) to
build its PyBullet scene, so the renders the ensemble learns from and the env's images cannot drift apart.
World frame: x right, y up, z horizontal (toward the robots' near side); metres; colours RGB in [0, 1].
"""

from __future__ import annotations

#: (centre, half extents) of the two blocks forming the gap: the front (z > 0) and the back (z < 0) one.
FRONT_BLOCK: tuple[tuple[float, float, float], tuple[float, float, float]] = ((0.0, 0.10, 0.10), (0.12, 0.10, 0.06))
BACK_BLOCK: tuple[tuple[float, float, float], tuple[float, float, float]] = ((0.0, 0.10, -0.10), (0.12, 0.10, 0.06))
#: Half the width of the slot between the blocks: z ∈ [-0.04, 0.04].
GAP_HALF_WIDTH = 0.04

#: The env's colours: table, obstacles, rope, and the KUKA's orange and blue links.
TABLE_COLOUR: tuple[float, float, float] = (0.75, 0.7, 0.6)
OBSTACLE_COLOUR: tuple[float, float, float] = (0.35, 0.45, 0.6)
ROPE_COLOUR: tuple[float, float, float] = (0.85, 0.15, 0.1)
ARM_COLOURS: tuple[tuple[float, float, float], tuple[float, float, float]] = ((1.0, 0.42, 0.04), (0.5, 0.7, 1.0))
