"""The tether task's costs: c_env on the true state (baselines, metrics) and c(z, σᶻ) for the cart-pole.

Paper (Sec. V-B): ``c(z_t, σᶻ_t) = δ_g·distToGoal + OffScreen(z_t) + 10·checkCollision(z_t) + β·σᶻ_t`` and
``c_env(x_t)`` the same without the β term, where δ_g is 0 if the goal was reached *before* t and 1 otherwise.

How the terms are read here (and why):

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
* ``uncertainty``: β·‖σᶻ[..., :3]‖₂, the norm of the one-step standard deviation over the position
  entries (cart x, mass x, mass y). They are in metres, the unit of the distance term, so β weighs an expected
  prediction error against distance to the goal directly; velocities (m/s, rad/s) would mix units, and their
  errors show up in the positions one step later anyway.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from lvspc_tether import geometry as g
from lvspc_tether import shapes
from lvspc_tether.tasks import Task

#: Index of each cart-pole state entry: z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] (the paper's order).
CART_X, MASS_X, MASS_Y, CART_VX, THETA_DOT = range(5)
CARTPOLE_STATE_DIM = 5
#: Entries of σᶻ the uncertainty term uses (the position entries, contiguous).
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


def _exclusive_any(flags: torch.Tensor) -> torch.Tensor:
    """``out[..., t]`` = any(flags[..., :t]) (False at t = 0): "happened before t"."""
    return (torch.cumsum(flags.to(torch.int32), dim=-1) - flags.to(torch.int32)) > 0


class CartpoleTetherCost:
    """The tether task cost on cart-pole trajectories ``z [K, T, 5]`` (any leading shape ``[..., T, 5]``)."""

    #: The uncertainty term reads the positions' σ only (by default), so MPPI skips the GP's variance on the
    #: velocities; ``sigma_entries`` (constructor) chooses others.
    sigma_entries: tuple[int, ...] = POSITION_ENTRIES

    def __init__(
        self,
        task: Task,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
        margin: float = g.COLLISION_MARGIN,
        slack_weight: float = g.SLACK_WEIGHT,
        slack_tension: float = g.SLACK_TENSION,
        stop_weight: float = g.STOP_WEIGHT,
        sigma_entries: tuple[int, ...] = POSITION_ENTRIES,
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
        self.sigma_entries = tuple(sigma_entries)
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
        return cls(Task.from_dict(task), device, dtype)

    # ------------------------------------------------------------------------------------ geometry
    def _positions(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        if z.shape[-1] != CARTPOLE_STATE_DIM:
            raise ValueError(f"cart-pole states have {CARTPOLE_STATE_DIM} entries, got z of shape {tuple(z.shape)}")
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

    def goal_memory(self, z: torch.Tensor) -> torch.Tensor:
        """δ_g ``[..., T]``: 0 where the goal was reached at an earlier step of the trajectory, else 1."""
        return (~_exclusive_any(self.reached(z))).to(z.dtype)

    # ------------------------------------------------------------------------------------ cost
    def terms(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> dict[str, torch.Tensor]:
        cart, mass = self._positions(z)
        delta = self.goal_memory(z)
        touched = _so_far(self.collides(z)).to(z.dtype)
        off = (shapes.off_screen(mass) | shapes.off_screen(cart)).to(z.dtype)
        std = sigma[..., list(self.sigma_entries)]
        return {
            "distance": delta * shapes.distance_to_goal(mass, self.goal),
            "off_screen": delta * (g.OFF_SCREEN_WEIGHT * off),
            "collision": delta * (g.COLLISION_WEIGHT * touched),
            "slack": delta * (self.slack_weight * (self.tension(z) < self.slack_tension).to(z.dtype)),
            "end_stop": delta * (self.stop_weight * _so_far(self.beyond_stops(z)).to(z.dtype)),
            "uncertainty": float(beta) * torch.linalg.vector_norm(std, dim=-1),
        }

    def __call__(self, z: torch.Tensor, sigma: torch.Tensor, u: torch.Tensor, beta: float) -> torch.Tensor:
        """Total cost ``[...]``: every term summed over the horizon."""
        per_step = torch.stack(list(self.terms(z, sigma, u, beta).values())).sum(dim=0)
        return per_step.sum(dim=-1)

    def goal_state(self) -> torch.Tensor:
        """A resting cart-pole state ``[5]`` whose mass overlaps the target while the pole stays clear of it.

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
        z = [cart[0], mass[0], mass[1], 0.0, 0.0]
        return torch.tensor(z, device=self.device, dtype=self.dtype)
