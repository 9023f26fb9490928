"""The tether task's costs: c_env on the true state (baselines, metrics) and two task costs for the cart-pole.

Paper (Sec. V-B): ``c(z_t, σᶻ_t) = δ_g·distToGoal + OffScreen(z_t) + 10·checkCollision(z_t) + β·σᶻ_t`` and
``c_env(x_t)`` the same without the β term, where δ_g is 0 if the goal was reached *before* t and 1 otherwise.
The core applies δ_g, β·‖σᶻ[sigma_entries]‖ and the sum (:mod:`lvspc_core.control.cost`); the classes here
supply the task terms on z and ``reached``.

* :class:`PaperTetherCost` (``cartpole_paper``) is the paper's cost, exactly (how each term is read: its
  docstring). What keeps its plans clear of what the straight pole mispredicts is the GP's σᶻ and β·σᶻ.
* :class:`CartpoleTetherCost` (``cartpole``, the default) is a designed cost: it adds what the paper's cost does
  not have (a collision margin, a touch memory, the ``slack`` and ``end_stop`` terms, δ_g on every term) so
  that the straight pole's plans hold for a bending tether without learning.

How the designed cost's terms are read (and why):

* ``distance``: δ_g[t]·‖mass_t − goal‖. δ_g is exclusive: the step that reaches the goal still pays its
  (small, < GOAL_TOLERANCE) distance, the steps after it pay nothing, because the task is to *hit* the target,
  not to stay there.
* ``collision``: 10·[the pole came within COLLISION_MARGIN of the target, or the cart touched it, at or before
  t]. The margin stands for what the straight pole does not model: the real tether bends and whips (true-state
  MPPI reached 21/40 test tasks without it, 37/40 with 0.1 m; ``geometry.COLLISION_MARGIN``). The env ends the episode at the first
  touch, so a predicted trajectory that touches is failed from then on; a memory (instead of the paper's
  per-step indicator) stops MPPI from trading one 10-cost step for a shorter path *through* the target:
  a touch costs 10 at every later step until the goal (if reached at all).
* ``off_screen``: 1 while the mass or the cart is outside the camera's view (0/1; MPPI ranks samples and
  needs no gradient, and the perception cannot see what is off screen, so a hard edge is the honest cost).
* distance, collision and off-screen all stop once the goal is reached: the real episode ends there, so
  nothing predicted after it can cost (a mass swinging through the target is followed by its tether).
* ``slack``: SLACK_WEIGHT while the pole's tension per unit mass, ``L·θ̇² + g·cos θ − ẍ_cart·sin θ`` (the
  radial force balance of the mass on a pole whose pivot accelerates at ẍ_cart), is below SLACK_TENSION
  (−4 m/s²): there a rigid pole pushes the mass hard where the real tether goes slack and folds, so the
  prediction, and the collision check on it, no longer hold. Not in the paper's cost: most tether collisions
  came from slack tethers (docs/results/tether.md, *Why episodes collide*), which the cart-pole can name from
  its own state.
  ẍ_cart is the backward difference of the cart velocity over one control period (the first step repeats
  the second's: the trajectory starts after the first action).
* ``end_stop``: STOP_WEIGHT·[the cart went beyond the slider's travel (SLIDER_RANGE) at or before t]. The
  cart-pole's rail is endless, the env's slider has stops: a plan that drives the cart past one counts on a
  state the env cannot reach, and the real cart stops dead there and whips its tether into the target (a
  traced true-state episode of test task 5 hit the stop at 4 m/s one step before the touch). A memory, like
  ``collision``, and as costly: nothing the plan predicts after the stop holds. Not in the paper's cost,
  whose rail presumably spans the view; here the view (±1.6 m) is wider than the travel (±1.2 m), so the
  off-screen term never priced it.
* uncertainty (the core's): β·‖σᶻ[..., :3]‖₂, the norm of the one-step standard deviation over the position
  entries (cart x, mass x, mass y; the spec's ``sigma_entries``). They are in metres, the unit of the distance
  term, so β weighs an expected prediction error against distance to the goal directly; velocities (m/s,
  rad/s) would mix units, and their errors show up in the positions one step later anyway.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from lvspc_core.contracts.specs import TaskTerms
from lvspc_tether import geometry as g
from lvspc_tether import shapes
from lvspc_tether.tasks import Task

#: Index of each cart-pole state entry: z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] (the paper's order).
CART_X, MASS_X, MASS_Y, CART_VX, THETA_DOT = range(5)
CARTPOLE_STATE_DIM = 5
#: Entries of σᶻ the designed cost's uncertainty term reads (the position entries, contiguous).
POSITION_ENTRIES = (CART_X, MASS_X, MASS_Y)


def env_cost(
    mass: np.ndarray,
    cart: np.ndarray,
    tether_points: np.ndarray,
    task: Task,
    reached_before: bool,
    touched: bool | None = None,
) -> float:
    """c_env of one true state: δ_g·dist + OffScreen + 10·(tether or cart touch), from true world positions.

    ``tether_points [P, 2]`` is the real tether's polyline (pivot … mass surface); ``reached_before`` is the
    goal memory (the env ends at the goal, so within an episode it is False at every step it prices).
    ``touched`` is the env's own finding for the whole step (a touch at any physics substep); None tests the
    given state alone.
    """
    goal = np.asarray(task.goal, dtype=float)
    delta = 0.0 if reached_before else 1.0
    dist = float(shapes.distance_to_goal(np.asarray(mass, float), goal))
    off = bool(shapes.off_screen(np.asarray(mass, float)) | shapes.off_screen(np.asarray(cart, float)))
    if touched is None:
        touched = bool(shapes.tether_hits_target(np.asarray(tether_points, float), goal, task.radius)) or bool(
            shapes.cart_hits_target(np.asarray(cart, float), goal, task.radius)
        )
    hit = bool(touched)
    return delta * (dist + g.OFF_SCREEN_WEIGHT * off + g.COLLISION_WEIGHT * hit)


def _so_far(flags: torch.Tensor) -> torch.Tensor:
    """``out[..., t]`` = any(flags[..., :t + 1]): "happened at or before t" (a cumulative count, not cummax,
    which is several times slower on CPU)."""
    return torch.cumsum(flags.to(torch.int32), dim=-1) > 0


class CartpoleTetherCost:
    """The designed tether task cost on cart-pole trajectories ``z [..., T, 5]``, not the paper's: it adds a
    collision margin, a touch memory, the ``slack`` and ``end_stop`` terms and δ_g on every term (each term and
    why: the module docstring; the paper's cost is :class:`PaperTetherCost`).

    Another model of this scene subclasses it: its states start with cart x, mass x, mass y (``state_dim``
    entries in all), and it says where its tether is slack (:meth:`slack`)."""

    #: Entries of the states this cost prices (the first three are cart x, mass x, mass y).
    state_dim: int = CARTPOLE_STATE_DIM

    def __init__(
        self,
        task: Task,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        margin: float = g.COLLISION_MARGIN,
        slack_weight: float = g.SLACK_WEIGHT,
        slack_tension: float = g.SLACK_TENSION,
        stop_weight: float = g.STOP_WEIGHT,
    ):
        if not 0.0 <= margin < 2 * g.MASS_RADIUS - g.TETHER_RADIUS:
            raise ValueError(
                f"collision margin {margin} m must be in [0, {2 * g.MASS_RADIUS - g.TETHER_RADIUS:.2f}): beyond it "
                "no state reaches the goal without the pole counting as a touch"
            )
        self.task = task
        self.device = torch.device(device)
        self.dtype = dtype
        self.goal = torch.tensor(task.goal, device=self.device, dtype=dtype)
        self.radius = float(task.radius)
        self.margin = float(margin)
        if slack_weight < 0:
            raise ValueError(f"slack weight {slack_weight} must be ≥ 0 (0 leaves slack unpriced)")
        self.slack_weight = float(slack_weight)
        self.slack_tension = float(slack_tension)
        if stop_weight < 0:
            raise ValueError(f"end-stop weight {stop_weight} must be ≥ 0 (0 leaves the slider's stops unpriced)")
        self.stop_weight = float(stop_weight)

    @classmethod
    def from_task(cls, task: Mapping[str, Any], device: torch.device | str, dtype: torch.dtype) -> CartpoleTetherCost:
        """The cost of one env task (``info["task"]``): the spec's factory."""
        return cls(Task.from_dict(task), device, dtype)

    # ------------------------------------------------------------------------------------ geometry
    def _positions(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if z.shape[-1] != self.state_dim:
            raise ValueError(
                f"{type(self).__name__} prices states of {self.state_dim} entries, got z of shape {tuple(z.shape)}"
            )
        cart = torch.stack([z[..., CART_X], torch.full_like(z[..., CART_X], g.RAIL_Y)], dim=-1)
        return cart, z[..., MASS_X : MASS_Y + 1]

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the mass disk overlaps the target disk."""
        _, mass = self._positions(z)
        return shapes.goal_reached(mass, self.goal, self.radius)

    def collides(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the pole (cart pivot to mass surface) comes within the margin of the target disk,
        or the cart overlaps it."""
        cart, mass = self._positions(z)
        return shapes.pole_hits_target(cart, mass, self.goal, self.radius + self.margin) | shapes.cart_hits_target(
            cart, self.goal, self.radius
        )

    def beyond_stops(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the cart is outside the slider's travel, where the env's cart cannot go."""
        x = z[..., CART_X]
        return (x < g.SLIDER_RANGE[0]) | (x > g.SLIDER_RANGE[1])

    def tension(self, z: torch.Tensor) -> torch.Tensor:
        """Tension per unit mass ``[..., T]`` (m/s²) the straight pole carries; below 0 it would push."""
        cart, mass = self._positions(z)
        dx, dy = mass[..., 0] - cart[..., 0], mass[..., 1] - cart[..., 1]
        length = torch.hypot(dx, dy).clamp_min(1e-6)
        v = z[..., CART_VX]
        accel = torch.diff(v, dim=-1) / g.CONTROL_DT
        accel = torch.cat([accel[..., :1], accel], dim=-1) if accel.shape[-1] else torch.zeros_like(v)
        return length * z[..., THETA_DOT].square() - (g.GRAVITY * dy + accel * dx) / length

    def slack(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the straight pole would have to push the mass (tension below SLACK_TENSION)."""
        return self.tension(z) < self.slack_tension

    def off_screen(self, z: torch.Tensor) -> torch.Tensor:
        """Bool ``[..., T]``: the mass or the cart is outside the camera's view."""
        cart, mass = self._positions(z)
        return shapes.off_screen(mass) | shapes.off_screen(cart)

    # ------------------------------------------------------------------------------------ cost
    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        """Every term stops once the goal is reached (δ_g): the real episode ends there."""
        _, mass = self._positions(z)
        return TaskTerms(
            gated={
                "distance": shapes.distance_to_goal(mass, self.goal),
                "off_screen": g.OFF_SCREEN_WEIGHT * self.off_screen(z).to(z.dtype),
                "collision": g.COLLISION_WEIGHT * _so_far(self.collides(z)).to(z.dtype),
                "slack": self.slack_weight * self.slack(z).to(z.dtype),
                "end_stop": self.stop_weight * _so_far(self.beyond_stops(z)).to(z.dtype),
            }
        )

    def goal_state(self) -> torch.Tensor:
        """A resting state ``[state_dim]`` whose mass overlaps the target while the pole stays clear of it.

        The mass sits on the line from the cart pivot to the target centre, short of the centre by the middle
        of the distances that reach the goal (< radius + MASS_RADIUS) and keep the pole, which ends on the mass
        surface on the far side, outside the margin (> radius + TETHER_RADIUS + margin − MASS_RADIUS).
        """
        gx, gy = self.task.goal
        shortest = self.radius + g.TETHER_RADIUS + self.margin - g.MASS_RADIUS
        short = 0.5 * (max(shortest, 0.0) + self.radius + g.MASS_RADIUS)
        reach = g.TETHER_LENGTH + short
        side = -1.0 if gx >= 0 else 1.0  # put the cart on the side with more rail
        dx = float(np.sqrt(max(reach * reach - (gy - g.RAIL_Y) ** 2, 0.0)))
        cart = np.array([gx + side * dx, g.RAIL_Y])
        goal = np.array([gx, gy])
        unit = (goal - cart) / np.linalg.norm(goal - cart)
        mass = goal - short * unit
        z = [cart[0], mass[0], mass[1]] + [0.0] * (self.state_dim - 3)
        return torch.tensor(z, device=self.device, dtype=self.dtype)


class PaperTetherCost(CartpoleTetherCost):
    """The paper's tether cost on cart-pole trajectories: ``δ_g·distToGoal + OffScreen + 10·checkCollision``
    (+ the core's β·σᶻ), nothing else.

    How the paper's text is read, term by term:

    * ``distToGoal``: ‖mass_t − goal‖ (the paper: "a euclidean distance to goal"), the only term δ_g gates: the
      formula puts δ_g on it alone.
    * ``OffScreen(z_t)``: 1 at each step the mass or the cart is outside the camera's view (no weight in the
      formula), whether or not the goal was reached.
    * ``checkCollision(z_t)``: a per-step indicator, 10 at each step the straight pole (cart pivot to mass
      surface) overlaps the target disk or the cart does, with no margin: the formula makes it a function of
      z_t alone, so there is no memory of an earlier touch, and it is not gated by δ_g. The cart counts
      because c is the paper's "equivalent cost based on the simple model state" of c_env, whose collision
      term here counts a tether or cart touch (:func:`env_cost`); the mass reaching the target is the goal.
    * ``β·σᶻ_t``: σᶻ_t is a vector; its Euclidean norm over every state entry (``sigma_entries`` None) is the
      scalar, as in the rope cost: the paper names no entries, and a norm over all of them is what ``σᶻ_t``
      without an index reads as. β rises to the paper's 2.0.

    No margin, no slack term, no end-stop term: the env's slider keeps its physical stops, and a plan that runs
    into them or slackens the tether is for the GP's σᶻ to price.
    """

    def __init__(self, task: Task, device: torch.device | str = "cpu", dtype: torch.dtype = torch.float32):
        super().__init__(task, device, dtype, margin=0.0, slack_weight=0.0, stop_weight=0.0)

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        _, mass = self._positions(z)
        return TaskTerms(
            gated={"distance": shapes.distance_to_goal(mass, self.goal)},
            ungated={
                "off_screen": g.OFF_SCREEN_WEIGHT * self.off_screen(z).to(z.dtype),
                "collision": g.COLLISION_WEIGHT * self.collides(z).to(z.dtype),
            },
        )
