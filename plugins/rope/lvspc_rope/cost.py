"""The rope env's task costs for the rigid-link model (paper, rope: distToGoal + β·σᶻ + 100·checkCollision).

The core applies δ_g, β·‖σᶻ‖ and the sum (:mod:`lvspc_core.control.cost`); the classes here supply the terms.

* :class:`PaperRopeCost` (``rigid_link_paper``) is the paper's cost, exactly: no δ_g, β rising to the paper's
  1000 (in our metres that makes β·‖σᶻ‖ ~50× the distance term; see below).
* :class:`RopeRigidLinkCost` (``rigid_link``, the default) is a designed cost: the paper's terms plus δ_g on the
  distance, and β_max = 30 instead of 1000.

Terms (both costs):

* ``goal``: the grid distance field (:mod:`lvspc_rope.distance_field`, the same one ``c_env`` uses) at the
  link's centre, the midpoint of the grippers, times δ_g. The paper's rope cost has no δ_g; it is kept here
  because the protocol asks for it and it changes nothing that matters: the env terminates as soon as the
  rope's centre reaches the goal, so what a planned trajectory does after reaching it is never executed, and
  with δ_g a plan that arrives earlier is (correctly) cheaper.
* uncertainty (the core's): β·‖σᶻ‖ (Euclidean norm over the six coordinates of the one-step GP standard
  deviation; the spec's ``sigma_entries`` is None).
* ``collision``: 100 per step at which the link (a segment of the rope's radius) meets an obstacle, a
  protrusion or the table (:mod:`lvspc_rope.collision`).

β rises from 0 to ``BETA_MAX`` over the first 10 episodes (the runner's ramp). The paper's 1000 is in its own
units; in ours (metres) it made β·‖σᶻ‖ 50× the distance term (docs/results/rope.md, "Uncertainty term"), so
``BETA_MAX`` = 30 (``--set beta_max=1000`` restores the paper's number).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from lvspc_core.contracts.specs import TaskTerms
from lvspc_rope import geometry
from lvspc_rope.collision import box_bounds, segment_collides
from lvspc_rope.distance_field import rope_distance_field

#: The GP's one-step ‖σᶻ‖ is 0.010-0.012 m on visited states; at 30 that is 0.30-0.36 per step, the scale of the
#: distance term (0.21 ± 0.07 per step). At the paper's 1000 it was 10.9 ± 0.9, and MPPI ranked plans by σ's noise.
BETA_MAX = 30.0
#: The paper's final β for the rope (its own units; see BETA_MAX).
PAPER_BETA_MAX = 1000.0
COLLISION_WEIGHT = 100.0
#: MPPI's λ for this cost. Trajectory totals here differ by tenths (0.2 m of distance per step), so the
#: core's λ = 1 averaged the samples almost uniformly: MPPI on the env's true gripper positions then hovered
#: above the gap and reached 0 of 2 test tasks in 75 steps; λ = 0.1 and 0.03 reached 5 of 5 in 18-46 steps.
MPPI_TEMPERATURE = 0.1
#: Length of the link in ``goal_state()``: the rope held at 92 % of its length, centred on the goal along x.
GOAL_LINK_LENGTH = 0.92 * geometry.ROPE_LENGTH


class RopeRigidLinkCost:
    """The designed rope cost for z = [p_L, p_R] and one task of the rope env (its ``info["task"]``): δ_g on the
    distance, which the paper's rope cost does not have."""

    def __init__(self, task: Mapping[str, Any], device: torch.device, dtype: torch.dtype) -> None:
        self.device, self.dtype = torch.device(device), dtype
        goal = tuple(float(v) for v in task.get("goal", geometry.GOAL))
        self.goal = torch.as_tensor(goal, device=self.device, dtype=dtype)
        self.radius = float(task.get("goal_radius", geometry.GOAL_RADIUS))
        obstacles = geometry.task_obstacles(task)
        self.field = rope_distance_field(obstacles=obstacles, goal=goal).torch(self.device, dtype)
        self.lower, self.upper = box_bounds(obstacles, geometry.ROPE_RADIUS, self.device, dtype)
        self.floor = geometry.TABLE_TOP + geometry.ROPE_RADIUS  # the table is a half-space: one comparison

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        centre = 0.5 * (z[..., 0:3] + z[..., 3:6])
        return torch.linalg.vector_norm(centre - self.goal, dim=-1) <= self.radius

    def goal_state(self) -> torch.Tensor:
        half = torch.tensor([0.5 * GOAL_LINK_LENGTH, 0.0, 0.0], device=self.device, dtype=self.dtype)
        return torch.cat([self.goal - half, self.goal + half])

    def distance(self, z: torch.Tensor) -> torch.Tensor:
        """The grid distance ``[..., T]`` of the link's centre to the goal."""
        return self.field(0.5 * (z[..., 0:3] + z[..., 3:6]))

    def collision(self, z: torch.Tensor) -> torch.Tensor:
        """COLLISION_WEIGHT ``[..., T]`` at each step the link meets an obstacle, a protrusion or the table."""
        low = torch.minimum(z[..., 1], z[..., 4]) <= self.floor
        return COLLISION_WEIGHT * (low | segment_collides(z[..., 0:3], z[..., 3:6], self.lower, self.upper)).to(z.dtype)

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={"goal": self.distance(z)}, ungated={"collision": self.collision(z)})


class PaperRopeCost(RopeRigidLinkCost):
    """The paper's rope cost: ``distToGoal + β·σᶻ + 100·checkCollision``, every term at every step (no δ_g)."""

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={}, ungated={"goal": self.distance(z), "collision": self.collision(z)})
