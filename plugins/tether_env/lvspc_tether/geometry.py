"""The tethered-mass task's fixed numbers: physics, camera, appearance, task region, time limit.

These numbers are shared *by value* with the cart-pole plugin (plugins never import each other): its
renderer draws a cart-pole where this env's camera would see the tethered mass in the same state, and its
nominal parameters describe this rig. Change one here and the pairing breaks silently, so they live in one
place and ``docs/tether.md`` lists them.

Frames: our world frame is x right, y up; MuJoCo's motion plane is its x–z plane (gravity −z), so world
(x, y) = MuJoCo (x, z). MuJoCo's y axis points away from the camera (depth only).
"""

from __future__ import annotations

import math

import numpy as np

from lvspc_core.contracts.specs import ImageSpec

# ----------------------------------------------------------------------------------------- physics
#: Control period (one env step) and the MuJoCo timestep inside it. FIELD-NOTES found 5 ms stable for a gently
#: driven 10-capsule chain, but jerky and pumping forces (a folding chain whipping its 10 g links) blew up at
#: 5 ms within 30 episodes. 2.5 ms (tether-v1) still diverged in 1.2% of 100-step bang-bang episodes (a cart
#: slammed into a stop whips the chain past ~500 rad/s), and in long run-on episodes; 1.25 ms diverged in none
#: of 10,000 (docs/tether.md, *The system*).
CONTROL_DT = 0.05
TIMESTEP = 0.00125
#: The timestep of tether-v1 (and tether_heavy-v0, tether_runon-v0), kept so runs made with it resume unchanged.
TIMESTEP_V1 = 0.0025

#: Slider (cart) on the rail at world y = 0, joint range in metres.
RAIL_Y = 0.0
SLIDER_RANGE = (-1.2, 1.2)
SLIDER_MASS = 1.0
#: Normalised control u ∈ [-1, 1] (clipped) is a force FORCE_GEAR·u newtons on the slider.
CONTROL_LIMIT = 1.0
FORCE_GEAR = 20.0
SLIDER_DAMPING = 0.0

#: Tether: rest length from the slider pivot to the mass *centre*; the chain covers all of it but the mass
#: radius, so the chain ends on the mass surface (what the tether can touch is exactly the visible tether).
TETHER_LENGTH = 1.0
MASS_RADIUS = 0.08
MASS = 0.5
N_LINKS = 10
LINK_LENGTH = (TETHER_LENGTH - MASS_RADIUS) / N_LINKS
TETHER_MASS = 0.1
#: Physical (and collision-test) radius of a tether link; the drawn capsule is thicker (TETHER_DRAW_RADIUS).
TETHER_RADIUS = 0.01
#: Per-hinge damping (N·m·s/rad) and armature: small, so the taut tether swings like a pendulum; no stiffness,
#: so a slack tether folds freely.
HINGE_DAMPING = 0.002
HINGE_ARMATURE = 1e-4
GRAVITY = 9.81

#: The tether counts as taut when the pivot–mass-centre distance is at least this fraction of TETHER_LENGTH.
TAUT_FRACTION = 0.97

# ----------------------------------------------------------------------------------------- camera
CAMERA = "tether/front"
#: Orthographic view: world x ∈ VIEW_X → columns 0..64 left→right, world y ∈ VIEW_Y → rows 64..0.
VIEW_X = (-1.6, 1.6)
VIEW_Y = (-1.4, 1.8)
IMAGE_SIZE = 64
PIXEL_SIZE = (VIEW_X[1] - VIEW_X[0]) / IMAGE_SIZE  # 0.05 m
#: MuJoCo's orthographic ``fovy`` is the vertical extent of the view in metres.
CAMERA_FOVY = VIEW_Y[1] - VIEW_Y[0]
IMAGE_SPEC = ImageSpec(IMAGE_SIZE, IMAGE_SIZE, streams=(1,), stream_names=("gray",))
#: Grayscale = ITU-R 601 luma of the rendered RGB (what PIL's ``convert("L")`` uses).
LUMA_WEIGHTS = (0.299, 0.587, 0.114)

# ----------------------------------------------------------------------------------------- appearance
#: Gray levels as rendered (flat shading: emissive materials, no lights, no shadows; a test checks them).
BACKGROUND_GRAY = 0.15
RAIL_GRAY = 0.6
#: The rail is drawn as a bar of this half-height centred on y = 0 (2 px, so the unantialiased render
#: always covers the two pixel rows around y = 0).
RAIL_HALF_HEIGHT = 0.03
CART_GRAY = 0.85
CART_HALF_SIZE = (0.15, 0.1)  # half width, half height (m): 6 × 4 px
TETHER_GRAY = 0.7
#: Drawn tether radius: a visual-only capsule per link, 1.6 px wide (a 1 cm tether is sub-pixel at 64×64).
TETHER_DRAW_RADIUS = 0.04
MASS_GRAY = 1.0
TARGET_GRAY = 0.45

# ----------------------------------------------------------------------------------------- task
#: Target disk radius; goal reached when the mass centre is within TARGET_RADIUS + MASS_RADIUS of its centre.
TARGET_RADIUS = 0.12
GOAL_TOLERANCE = TARGET_RADIUS + MASS_RADIUS
#: Region targets are drawn from. A target's top edge (y ≤ -0.18) stays below the cart's bottom edge (y = -0.1),
#: so the cart can never touch a target,
#: and its bottom is GOAL_TOLERANCE + 0.05 above the hanging mass (y = -TETHER_LENGTH), so hanging still
#: never reaches a goal: the controller has to swing. Every point is reachable with the cart inside its range
#: (the mass sits on a 1 m circle around a pivot that can be anywhere in SLIDER_RANGE).
TARGET_X = (-1.0, 1.0)
TARGET_Y = (-0.75, -0.3)
#: Initial cart position range, and the least horizontal gap between the hanging tether and the target's
#: edge at reset (so no episode starts in contact).
INIT_CART_X = (-0.6, 0.6)
INIT_CLEARANCE = 0.15
#: Small seeded perturbation of the initial hinge angles (rad, standard deviation).
INIT_ANGLE_STD = 0.02

#: Seed and size of the fixed test-task set (goals rounded to the cm, identical on every machine).
TEST_TASK_SEED = 20210415
N_TEST_TASKS = 10

#: Episode time limit: 100 steps = 5 s = 2.5 periods of the 1 m pendulum (2π√(L/g) ≈ 2.0 s); pumping the
#: mass up to the highest targets takes one to two swings, leaving time for an approach and a second try.
MAX_STEPS = 100

#: The task cost counts the cart-pole's straight pole as touching the target within this extra distance (m).
#: The real tether bends and whips where the pole does not; with no margin, MPPI on the env's *true* cart-pole
#: state reached 21/40 test tasks (seeds 0-3), with 0.075 m 34/40, with 0.1 m 37/40, with 0.125 m 20/40 (the
#: window between touching and reaching gets too narrow); docs/tether.md. The env's own test has no margin.
COLLISION_MARGIN = 0.1

#: The task cost's ``slack`` term: a cart-pole step whose pole would have to *push* the mass (tension per unit
#: mass below SLACK_TENSION, m/s²) costs SLACK_WEIGHT; a tether cannot push, so there it goes slack and folds,
#: and the straight-pole prediction (and its collision check) stops holding. At a threshold of 0 the jittery
#: MPPI samples of every swing count as slack and plans stop swinging (14 of 30 perception test episodes ran
#: out of time); at −4 the learned controllers collided in 5 of 90 test episodes instead of 14, succeeding in
#: 81 instead of 75; true-state MPPI 35/40 against 37/40 without the term (docs/results/tether.md, docs/tether.md).
SLACK_TENSION = -4.0
SLACK_WEIGHT = 1.0

#: The task cost's ``end_stop`` term: at every step from the first one with the cart-pole's cart beyond
#: SLIDER_RANGE (the env's slider stops; the cart-pole's rail has none), a plan pays STOP_WEIGHT, as much as
#: a touch. Without it, plans drove the cart past a stop at up to 4 m/s; the real cart stopped dead and its
#: tether whipped into the target. True-state MPPI on the test tasks (6 seeds, random starts): 53/60 without
#: the term, 60/60 with it; three finished `no-gp` controllers on 60 held-out tasks: 155 → 179 of 180
#: (docs/tether.md, docs/results/tether.md).
STOP_WEIGHT = 10.0

#: Environment cost weights: c_env = δ_g·dist + OFF_SCREEN_WEIGHT·OffScreen + COLLISION_WEIGHT·collision.
COLLISION_WEIGHT = 10.0
OFF_SCREEN_WEIGHT = 1.0
#: The paper's final uncertainty weight for the tether task.
BETA_MAX = 2.0
#: MPPI's λ for this cost (distance ~0.5 per step, touches 10): true-state MPPI reached 37/40 test tasks.
MPPI_TEMPERATURE = 1.0


def pendulum_period(length: float = TETHER_LENGTH, gravity: float = GRAVITY) -> float:
    """Small-oscillation period 2π√(L/g) of a point pendulum (the taut-tether reference)."""
    return 2.0 * math.pi * math.sqrt(length / gravity)


def world_to_pixel(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Continuous (row, col) of world points in the 64×64 image; integer values are pixel centres."""
    col = (np.asarray(x) - VIEW_X[0]) / PIXEL_SIZE - 0.5
    row = (VIEW_Y[1] - np.asarray(y)) / PIXEL_SIZE - 0.5
    return row, col
