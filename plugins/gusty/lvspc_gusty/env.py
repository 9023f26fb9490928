"""The gusty cart-pole environment: the cart-pole itself, a gust band it does not model, seen by its renderer.

The true system is :mod:`lvspc_gusty.dynamics` (the ``cartpole`` model at its nominal ρ, integrated finely,
plus the gust); images are :class:`lvspc_cartpole.CartPoleRenderer` frames under one fixed
appearance (:data:`APPEARANCE`, inside the renderer's randomisation, the target drawn as its first
distractor disk), so the ``cartpole_front`` ensemble sees what it was trained on. The task is the tether
task's: hit the target with the mass without the pole or the cart touching it. Events are checked after every
substep, as the tether env does (a fast mass crosses the goal region within one control period).

``info`` of ``reset`` and ``step``:

* ``goal_reached``, ``failed``, ``failure_reason`` (``"pole_collision"``, ``"cart_collision"``, ``"off_screen"``
  or None), ``events`` = {``goal_reached``, ``pole_collision``, ``cart_collision``, ``off_screen``,
  ``in_gust``}; off screen (mass or cart outside the camera's view) ends the episode as a failure, since the
  camera no longer sees the state; ``in_gust``: the mass centre was inside the band at some substep;
* ``true_state``: the cart-pole state z = [x_cart, x_mass, y_mass, ẋ_cart, θ̇] (float64 [5]);
* ``mass_position``, ``mass_velocity``, ``cart_position`` (world [x, y]), ``cart_velocity`` (m/s), as the
  tether env names them;
* ``env_cost`` (c_env of :func:`lvspc_tether.cost.env_cost` on the straight pole), ``task``, ``step``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from lvspc_cartpole import RAIL_Y, CartPoleRenderer, states_from_angles
from lvspc_tether import cost, shapes
from lvspc_tether import geometry as tether

from lvspc_gusty import dynamics, tasks
from lvspc_gusty import geometry as g

POLE_COLLISION = "pole_collision"
CART_COLLISION = "cart_collision"
OFF_SCREEN = "off_screen"
IN_GUST = "in_gust"
EVENT_NAMES = ("goal_reached", POLE_COLLISION, CART_COLLISION, OFF_SCREEN, IN_GUST)
FAILURES = (POLE_COLLISION, CART_COLLISION, OFF_SCREEN)

#: The one appearance of every frame, one row per key of the renderer's appearance, each value inside
#: :class:`lvspc_cartpole.AppearanceRanges` (the tether env's look: dark background, light cart,
#: a straight pole, a bright 0.08 m mass, the target a medium-gray disk behind the cart-pole).
APPEARANCE: dict[str, np.ndarray] = {
    **{
        key: np.array([value], dtype=np.float32)
        for key, value in {
            "background": 0.15,
            "gradient_x": 0.0,
            "gradient_y": 0.0,
            "rail_intensity": 0.6,
            "rail_half_width": 0.025,
            "cart_half_width": 0.15,
            "cart_half_height": 0.1,
            "cart_intensity": 0.85,
            "pole_radius": 0.04,
            "pole_bend": 0.0,
            "pole_intensity": 0.7,
            "mass_radius": tether.MASS_RADIUS,
            "mass_intensity": 1.0,
            "noise_std": 0.01,
        }.items()
    },
    "distractor_visible": np.array([[1.0, 0.0]], dtype=np.float32),
    "distractor_front": np.array([[0.0, 0.0]], dtype=np.float32),
    "distractor_x": np.array([[0.0, 0.0]], dtype=np.float32),  # the target's centre, set per task
    "distractor_y": np.array([[0.0, 0.0]], dtype=np.float32),
    "distractor_half_width": np.array([[tether.TARGET_RADIUS, 0.1]], dtype=np.float32),
    "distractor_half_height": np.array([[tether.TARGET_RADIUS, 0.1]], dtype=np.float32),
    "distractor_corner": np.array([[tether.TARGET_RADIUS, 0.1]], dtype=np.float32),
    "distractor_intensity": np.array([[tether.TARGET_GRAY, 0.5]], dtype=np.float32),
    "noise_tile": np.array([0], dtype=np.int64),
    "noise_shift": np.array([[0, 0]], dtype=np.int64),
}


class GustyEnv:
    """The cart-pole with a gust band; the renderer draws every observation."""

    image_spec = g.IMAGE_SPEC
    action_low = np.array([-1.0])
    action_high = np.array([1.0])
    def __init__(self, max_steps: int = g.MAX_STEPS, gust_force: float = g.GUST_FORCE) -> None:
        """``gust_force=0`` gives the calm cart-pole (the same tasks without the gust), for reference runs."""
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        self.max_steps = max_steps
        self.gust_force = float(gust_force)
        #: The band and its force, for diagnostics that draw it: world x range, y range (m), force (N, + = right).
        self.band = {"x": g.BAND_X, "y": g.BAND_Y, "force": self.gust_force}
        self._renderer = CartPoleRenderer()
        self._appearance = {key: value.copy() for key, value in APPEARANCE.items()}
        self._rng = np.random.default_rng()
        self._task: tasks.GustyTask | None = None
        self._z = np.zeros(5)
        self._steps = 0
        self._done = False

    # ------------------------------------------------------------------------------------ API
    def test_tasks(self) -> list[dict[str, Any]]:
        return tasks.test_tasks()

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a trial: the mass hanging (a small seeded angle) below the task's cart start, at rest.

        ``options``: ``"task"`` (a dict as in :mod:`lvspc_gusty.tasks`; default: drawn from the seed).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        given = options.get("task")
        task = tasks.GustyTask.from_dict(given) if given is not None else tasks.sample_task(self._rng)
        angle = self._rng.normal(0.0, g.INIT_ANGLE_STD)
        self._z = states_from_angles(
            np.array(task.cart_x), np.array(angle), np.array(g.POLE_LENGTH), np.array(0.0), np.array(0.0)
        ).astype(np.float64)
        self._appearance["distractor_x"][0, 0] = task.target.goal[0]
        self._appearance["distractor_y"][0, 0] = task.target.goal[1]
        self._task = task
        self._steps = 0
        self._done = False
        events = self._events()
        events[IN_GUST] = bool(dynamics.in_band(self._z[1], self._z[2]))
        return self._observe(), self._info(events)

    def step(self, action: np.ndarray | float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply u (clipped to [-1, 1]; 20 N·u on the cart) for one control period."""
        if self._task is None or self._done:
            raise RuntimeError("call reset() before step(): the episode has not started or has ended")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (1,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be one finite number (shape (1,)), got {action!r}")
        u = float(np.clip(a[0], -1.0, 1.0))
        events = {name: False for name in EVENT_NAMES}
        for _ in range(dynamics.SUBSTEPS):
            self._z = dynamics.substep(self._z, u, self.gust_force)
            events[IN_GUST] |= bool(dynamics.in_band(self._z[1], self._z[2]))
            now = self._events()
            if any(now[name] for name in FAILURES) or now["goal_reached"]:
                events.update(now)
                break
        if not np.all(np.isfinite(self._z)):
            self._done = True
            raise RuntimeError(f"the gusty cart-pole state became non-finite at step {self._steps + 1}")
        self._steps += 1
        terminated = events["goal_reached"] or any(events[name] for name in FAILURES)
        truncated = not terminated and self._steps >= self.max_steps
        self._done = terminated or truncated
        info = self._info(events)
        return self._observe(), -info["env_cost"], terminated, truncated, info

    def render(self) -> np.ndarray:
        """The current camera image, float32 ``[1, 64, 64]``."""
        return self._observe()

    def close(self) -> None:
        """Nothing to release (the renderer holds only tensors); safe to call twice."""

    # ------------------------------------------------------------------------------------ internals
    def _cart(self) -> np.ndarray:
        return np.array([self._z[0], RAIL_Y])

    def _mass(self) -> np.ndarray:
        return self._z[1:3].copy()

    def _mass_velocity(self) -> np.ndarray:
        """d/dt of the mass centre: the cart's velocity plus ω × (mass − pivot)."""
        rel = self._mass() - self._cart()
        return np.array([self._z[3] - self._z[4] * rel[1], self._z[4] * rel[0]])

    def _events(self) -> dict[str, bool]:
        """The task events of the current state (a touch wins over the goal in the same substep)."""
        assert self._task is not None
        goal, radius = np.asarray(self._task.target.goal), self._task.target.radius
        cart, mass = self._cart(), self._mass()
        collision = bool(shapes.pole_hits_target(cart, mass, goal, radius))
        cart_hit = bool(shapes.cart_hits_target(cart, goal, radius))
        off = bool(shapes.off_screen(mass) | shapes.off_screen(cart))
        reached = bool(shapes.goal_reached(mass, goal, radius)) and not (collision or cart_hit or off)
        return {"goal_reached": reached, POLE_COLLISION: collision, CART_COLLISION: cart_hit, OFF_SCREEN: off, IN_GUST: False}

    def _observe(self) -> np.ndarray:
        return self._renderer.render(self._z[None], self._appearance)[0]

    def _info(self, events: dict[str, bool]) -> dict[str, Any]:
        assert self._task is not None
        cart, mass = self._cart(), self._mass()
        pole = np.stack([cart, shapes.mass_attachment(cart, mass)])
        c_env = cost.env_cost(mass, cart, pole, self._task.target, reached_before=False)
        return {
            "goal_reached": events["goal_reached"],
            "failed": any(events[name] for name in FAILURES),
            "failure_reason": next((name for name in FAILURES if events[name]), None),
            "events": dict(events),
            "true_state": self._z.copy(),
            "env_cost": float(c_env),
            "task": self._task.to_dict(),
            "mass_position": mass,
            "mass_velocity": self._mass_velocity(),
            "cart_position": cart,
            "cart_velocity": float(self._z[3]),
            "step": self._steps,
        }
