"""The fixed geometry of the rope task: table, obstacles, protrusions, goal, rope and workspace.

Everything is in the lvspc world frame shared with the rigid-link model: x right, y up, z horizontal (toward
the robots' near side, the bottom of the overhead image). Units are metres. The layout is fixed across
trials (paper: "the goal and obstacle configuration for the task remain fixed"); only the grippers' start
positions vary. The blocks, the gap and the step bound are the rigid-link plugin's (:mod:`lvspc_rigid_link.geometry`,
whose renderer randomizes obstacles around them), so the two cannot drift apart.

Layout (top view, camera looking down −y)::

        z = -0.16 ┌──────── back block ────────┐        gap: z ∈ [-0.04, 0.04], open at both x ends,
                  └───────────────▄────────────┘  ← protrusion on the back block's inner face (x = +0.06)
        z =  0    ·  ·  ·  goal (0, 0.09, 0)  ·  ·
                  ┌──────▀─────────────────────┐  ← protrusion on the front block's inner face (x = -0.06)
        z = +0.16 └──────── front block ───────┘
                  x = -0.12                 x = 0.12
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lvspc_rigid_link import MAX_STEP
from lvspc_rigid_link.geometry import BACK_BLOCK, FRONT_BLOCK, GAP_HALF_WIDTH


@dataclass(frozen=True)
class Box:
    """An axis-aligned box: what PyBullet builds, what the collision check and the distance field block."""

    name: str
    centre: tuple[float, float, float]
    half_extents: tuple[float, float, float]
    snag: bool = False  # a protrusion: rope contact with it counts as snagging

    @property
    def lower(self) -> np.ndarray:
        return np.asarray(self.centre) - np.asarray(self.half_extents)

    @property
    def upper(self) -> np.ndarray:
        return np.asarray(self.centre) + np.asarray(self.half_extents)


TABLE_TOP = 0.0


def obstacles(protrusion_x: float = 0.06, protrusion_length: float = 0.04, protrusion_depth: float = 0.02) -> tuple[Box, ...]:
    """The two blocks forming the slot, and one protrusion on each inner face at the top of the slot.

    The protrusions are staggered: the front one centred at x = −``protrusion_x``, the back one at +``protrusion_x``,
    each ``protrusion_length`` long in x and reaching ``protrusion_depth`` into the 8 cm slot. The defaults are
    the task's; the others probe what makes a snag hold (docs/results/rope.md, *What makes a snag hold*).
    """
    if not 0.0 < protrusion_depth < GAP_HALF_WIDTH:
        raise ValueError(f"protrusion_depth={protrusion_depth}: it must be in (0, {GAP_HALF_WIDTH}) m, or the slot closes")
    if protrusion_length <= 0.0 or abs(protrusion_x) + 0.5 * protrusion_length > 0.12:
        raise ValueError(
            f"protrusion_x={protrusion_x}, protrusion_length={protrusion_length}: a protrusion must have a positive "
            "length and lie on its block's face, |x| + length/2 <= 0.12 m"
        )
    half = (0.5 * protrusion_length, 0.02, 0.5 * protrusion_depth)
    inner = GAP_HALF_WIDTH - 0.5 * protrusion_depth
    return (
        Box("front_block", *FRONT_BLOCK),
        Box("back_block", *BACK_BLOCK),
        Box("front_protrusion", (-protrusion_x, 0.18, inner), half, snag=True),
        Box("back_protrusion", (protrusion_x, 0.18, -inner), half, snag=True),
    )


#: The task's obstacles: a rope lowered at an angle, or sagging, catches on the protrusions.
OBSTACLES: tuple[Box, ...] = obstacles()


def boxes_to_json(boxes: tuple[Box, ...]) -> list[dict[str, object]]:
    """Boxes as JSON-able values (a task's ``obstacles``)."""
    return [{"name": b.name, "centre": list(b.centre), "half_extents": list(b.half_extents), "snag": b.snag} for b in boxes]


def task_obstacles(task: Mapping[str, Any]) -> tuple[Box, ...]:
    """The obstacles of a task dict: its ``obstacles`` if it names them, else the task's fixed ones."""
    if "obstacles" not in task:
        return OBSTACLES
    return tuple(
        Box(str(b["name"]), tuple(map(float, b["centre"])), tuple(map(float, b["half_extents"])), bool(b["snag"]))
        for b in task["obstacles"]
    )

#: The table, as a box whose top face is the floor of the workspace (collision check and distance field).
TABLE = Box("table", (0.0, TABLE_TOP - 0.05, 0.0), (1.2, 0.05, 1.2))

#: Centre of the gap: the rope's centre must come within GOAL_RADIUS of it.
GOAL: tuple[float, float, float] = (0.0, 0.09, 0.0)
#: 5 cm: a taut rope still sags ~4.5 cm below its ends, so the rope centre is inside the radius when the
#: grippers' midpoint is at the goal (the rigid-link picture), and the gap's walls bound it in z anyway.
GOAL_RADIUS = 0.05
#: A goal below the protrusions (their underside is at 0.16 m), so the rope must pass them (``rope_armless_deep``):
#: there the true-state rigid-link controller fails as the paper's rigid-link-only one does, mostly by snagging
#: (6 / 10 test tasks; docs/results/rope.md, *Deeper goals at the true state*).
DEEP_GOAL: tuple[float, float, float] = (0.0, 0.07, 0.0)
DEEP_GOAL_RADIUS = 0.03

ROPE_LENGTH = 0.5
ROPE_RADIUS = 0.01
ROPE_SEGMENTS = 18

#: Where the grippers may go (the env clips its gripper targets to this box; the arms reach all of it).
WORKSPACE_LOWER: tuple[float, float, float] = (-0.45, 0.04, -0.30)
WORKSPACE_UPPER: tuple[float, float, float] = (0.45, 0.50, 0.40)

#: The grippers cannot pull the rope longer than itself: targets are pulled in symmetrically past this.
MAX_GRIPPER_DISTANCE = ROPE_LENGTH

# MAX_STEP (imported above, the rigid-link model's bound) is the largest gripper displacement per 0.1 s control
# step (m): 0.3 m/s keeps the rope's swing small.

def check_goal(goal: tuple[float, float, float], radius: float) -> tuple[tuple[float, float, float], float]:
    """``(goal, radius)`` as floats, or ValueError unless the goal is a point inside the workspace and the
    radius positive (``RopeEnv(goal=...)``)."""
    point = np.asarray(goal, dtype=np.float64)
    if point.shape != (3,) or np.any(point < WORKSPACE_LOWER) or np.any(point > WORKSPACE_UPPER) or radius <= 0.0:
        raise ValueError(
            f"goal={tuple(goal)}, goal_radius={radius}: the goal must be a point (x, y, z) inside the workspace "
            f"{WORKSPACE_LOWER}..{WORKSPACE_UPPER} and the radius positive (m)"
        )
    return (float(point[0]), float(point[1]), float(point[2])), float(radius)


#: Bounding box of the distance field (a margin around the workspace so rope centres outside it stay finite).
FIELD_LOWER: tuple[float, float, float] = (-0.50, 0.0, -0.36)
FIELD_UPPER: tuple[float, float, float] = (0.50, 0.56, 0.46)
FIELD_RESOLUTION = 0.02


#: Gripper distance of the starts as a fraction of the rope's length: nearly taut, so the rope sags 5–8 cm.
TAUT_RANGE: tuple[float, float] = (0.93, 0.99)


def start_distribution(
    rng: np.random.Generator, taut: tuple[float, float] = TAUT_RANGE
) -> tuple[np.ndarray, np.ndarray]:
    """One start (p_L, p_R): the rope above and in front of the near (front) block, its grippers ``taut``
    (a range of fractions of the rope's length) apart.

    At the default 93–99 % the rope sags 5–8 cm (the rigid-link approximation is fair but not exact); at 80 %
    it sags ~12 cm. The link is roughly along x with a few centimetres of skew. Every ``taut`` draws the same
    random numbers, so the same seed gives the same centres and skews at any slack.
    """
    centre = np.array(
        [rng.uniform(-0.06, 0.06), rng.uniform(0.26, 0.38), rng.uniform(0.20, 0.30)], dtype=np.float64
    )
    half = 0.5 * ROPE_LENGTH * rng.uniform(*taut)
    skew = np.array([0.0, rng.uniform(-0.03, 0.03), rng.uniform(-0.05, 0.05)])
    direction = np.array([1.0, 0.0, 0.0]) * half + 0.5 * skew
    direction *= half / np.linalg.norm(direction)
    return centre - direction, centre + direction


TEST_TASK_SEED = 20210406
#: The episode time limit in control steps (0.1 s each), here with the task rather than in the PyBullet env
#: so that registering the env does not import PyBullet.
MAX_STEPS = 75


def test_starts(count: int = 10, taut: tuple[float, float] = TAUT_RANGE) -> list[tuple[np.ndarray, np.ndarray]]:
    """The fixed, seeded set of evaluation starts (identical on every call and machine)."""
    rng = np.random.default_rng(TEST_TASK_SEED)
    return [start_distribution(rng, taut) for _ in range(count)]
