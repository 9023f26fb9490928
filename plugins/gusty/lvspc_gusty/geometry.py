"""The gusty cart-pole task's fixed numbers: the gust band, the task layout, the one appearance.

World frame and camera are the cart-pole renderer's (:data:`lvspc_cartpole.FRONT_VIEW`, the tether env's
front view, named :data:`lvspc_cartpole.FRONT_CAMERA`): x right, y up, rail at y = 0. Target, pole and mass sizes are the tether
task's (:mod:`lvspc_tether.geometry`), so its shapes and its task cost apply unchanged.
"""

from __future__ import annotations

from lvspc_cartpole import FRONT_CAMERA, FRONT_VIEW

CAMERA = FRONT_CAMERA
IMAGE_SPEC = FRONT_VIEW.image_spec

# ----------------------------------------------------------------------------------------- the gust
#: The band (world x range, y range) in which the gust pushes the mass; draw it from these two. It covers the
#: low corridor between the cart starts and the targets, from below the hanging mass (y = -1) up to 0.75 m
#: under the rail: a mass carried low towards a target crosses it, one swung up on the left passes above it.
BAND_X = (-0.35, 0.15)
BAND_Y = (-1.1, -0.75)
#: Horizontal force on the mass inside the band (N, + = right).
GUST_FORCE = 12.0

# ----------------------------------------------------------------------------------------- task
#: Pole length of every episode (the renderer's data covers 0.7-1.3 m; the tether's rest length is 1 m).
POLE_LENGTH = 1.0
#: Targets are drawn from GOAL_X × GOAL_Y (right of the band, high enough that the swing from below crosses
#: it) and cart starts from START_X (left of it); every cart start must lie within START_LIMIT.
GOAL_X = (0.25, 0.6)
GOAL_Y = (-0.45, -0.35)
START_X = (-0.7, -0.5)
START_LIMIT = (-1.2, 1.2)
#: Standard deviation (rad) of the seeded initial pole angle.
INIT_ANGLE_STD = 0.02
#: Episode time limit: 5 s, as the tether task's.
MAX_STEPS = 100
#: Seed and size of the fixed test-task set.
TEST_TASK_SEED = 20260126
N_TEST_TASKS = 10
