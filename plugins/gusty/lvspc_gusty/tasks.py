"""Tasks of the gusty cart-pole: a target right of the gust band and a cart start left of it.

A task is the tether task's dict plus the cart's start, ``{"goal": [x, y], "radius": r, "cart_x": x0}``, so the
tether task cost reads it unchanged (:class:`lvspc_tether.tasks.Task` ignores ``cart_x``). The start is part
of the task, not drawn per seed, because where the band lies between start and goal is what the test is about.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from lvspc_tether import geometry as tether
from lvspc_tether.tasks import Task

from lvspc_gusty import geometry as g


@dataclass(frozen=True)
class GustyTask:
    """One trial: the target and the cart's start on the rail (the mass hangs below it)."""

    target: Task
    cart_x: float

    def __post_init__(self) -> None:
        if not (np.isfinite(self.cart_x) and g.START_LIMIT[0] <= self.cart_x <= g.START_LIMIT[1]):
            raise ValueError(f"task cart_x must be a number in {g.START_LIMIT}, got {self.cart_x!r}")

    def to_dict(self) -> dict[str, Any]:
        return {**self.target.to_dict(), "cart_x": float(self.cart_x)}

    @classmethod
    def from_dict(cls, task: Mapping[str, Any]) -> GustyTask:
        if "cart_x" not in task:
            raise ValueError(f"a cartpole_gusty task needs 'cart_x' (the cart's start) besides 'goal'; got keys {sorted(task)}")
        return cls(Task.from_dict(task), float(task["cart_x"]))


def sample_task(rng: np.random.Generator) -> GustyTask:
    """A target uniform in GOAL_X × GOAL_Y and a start uniform in START_X, rounded to the centimetre."""
    goal = (round(float(rng.uniform(*g.GOAL_X)), 2), round(float(rng.uniform(*g.GOAL_Y)), 2))
    return GustyTask(Task(goal=goal, radius=tether.TARGET_RADIUS), round(float(rng.uniform(*g.START_X)), 2))


def test_tasks() -> list[dict[str, Any]]:
    """The N_TEST_TASKS fixed tasks every evaluation uses: drawn once from TEST_TASK_SEED and rounded."""
    rng = np.random.default_rng(g.TEST_TASK_SEED)
    return [sample_task(rng).to_dict() for _ in range(g.N_TEST_TASKS)]
