"""Tasks of the tethered-mass env: a target (goal centre and radius) per trial, and the fixed test set.

A task is the JSON-able dict the env puts in ``info["task"]`` and the task cost is built from:
``{"goal": [x, y], "radius": r}`` in world coordinates (x right, y up, metres).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lvspc_tether import geometry as g


@dataclass(frozen=True)
class Task:
    """One trial's target."""

    goal: tuple[float, float]
    radius: float = g.TARGET_RADIUS

    def __post_init__(self) -> None:
        if len(self.goal) != 2 or not all(np.isfinite(self.goal)):
            raise ValueError(f"task goal must be two finite numbers [x, y], got {self.goal!r}")
        if not (np.isfinite(self.radius) and self.radius > 0):
            raise ValueError(f"task radius must be a positive number, got {self.radius!r}")

    def to_dict(self) -> dict[str, Any]:
        return {"goal": [float(self.goal[0]), float(self.goal[1])], "radius": float(self.radius)}

    @classmethod
    def from_dict(cls, task: Mapping[str, Any]) -> Task:
        if "goal" not in task:
            raise ValueError(f"a tether task needs a 'goal' [x, y]; got keys {sorted(task)}")
        goal = tuple(float(v) for v in np.asarray(task["goal"], dtype=float).reshape(-1))
        return cls(goal=goal, radius=float(task.get("radius", g.TARGET_RADIUS)))  # type: ignore[arg-type]


def sample_task(rng: np.random.Generator) -> Task:
    """A target uniform in TARGET_X × TARGET_Y, rounded to the centimetre (so it prints and replays exactly)."""
    x = rng.uniform(*g.TARGET_X)
    y = rng.uniform(*g.TARGET_Y)
    return Task(goal=(round(float(x), 2), round(float(y), 2)))


def test_tasks() -> list[dict[str, Any]]:
    """The N_TEST_TASKS fixed tasks every evaluation uses: drawn once from TEST_TASK_SEED and rounded."""
    rng = np.random.default_rng(g.TEST_TASK_SEED)
    return [sample_task(rng).to_dict() for _ in range(g.N_TEST_TASKS)]


def allowed_initial_cart_x(task: Task) -> list[tuple[float, float]]:
    """Intervals of INIT_CART_X where the hanging tether clears the target by at least INIT_CLEARANCE."""
    lo, hi = g.INIT_CART_X
    gap = task.radius + g.TETHER_RADIUS + g.INIT_CLEARANCE
    gx, gy = task.goal
    # the hanging tether spans y in [-TETHER_LENGTH, 0]; a target clear of that band constrains nothing
    if gy - task.radius > 0.0 or gy + task.radius < -g.TETHER_LENGTH - g.MASS_RADIUS:
        return [(lo, hi)]
    pieces = [(lo, min(hi, gx - gap)), (max(lo, gx + gap), hi)]
    return [(a, b) for a, b in pieces if b > a]


def sample_initial_cart_x(rng: np.random.Generator, task: Task) -> float:
    """A cart start uniform over :func:`allowed_initial_cart_x` (one draw, no rejection loop)."""
    pieces = allowed_initial_cart_x(task)
    if not pieces:
        raise ValueError(f"no initial cart position in {g.INIT_CART_X} clears the target of task {task}")
    lengths = np.array([b - a for a, b in pieces])
    s = rng.uniform(0.0, float(lengths.sum()))
    for (a, _), length in zip(pieces, lengths):
        if s <= length:
            return float(a + s)
        s -= length
    return float(pieces[-1][1])
