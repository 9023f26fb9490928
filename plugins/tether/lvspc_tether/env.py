"""The tethered-mass environment: a MuJoCo chain swung by a slider, seen by a fixed 64×64 grayscale camera.

Gymnasium-style (``reset``/``step``/``close``), following :class:`lvspc_core.contracts.specs.ComplexEnv`. Task events
are checked after every MuJoCo substep, not only at the control rate: at 5 m/s the mass covers 25 cm in one
50 ms step, more than the goal region's radius, so a once-per-step test would miss hits and touches.
The first event ends the episode (a touch and a goal in the same substep count as a touch).
:class:`RunOnTetherEnv` is the same task with the paper's episodes, which end only at the goal or the time
limit: a touch is no failure there, only a cost (10 for every step in which the tether or cart touched).

``info`` of ``reset`` and ``step``:

* ``goal_reached``, ``failed``, ``failure_reason`` (``"tether_collision"``, ``"cart_collision"`` or None),
  ``events`` = {``goal_reached``, ``tether_collision``, ``cart_collision``, ``off_screen``} (off screen: the mass
  centre is outside the camera's view at the end of the step; not a failure, the episode goes on and the cost
  pays for it; a cart touch needs a hand-made target: sampled ones stay below the cart);
* ``true_state``: float64 ``[TRUE_STATE_DIM]`` laid out as :data:`TRUE_STATE_LAYOUT` (qpos, qvel, then the
  mass centre, its velocity and the cart pivot in world (x, y)); :func:`unpack_true_state` names the parts;
* ``mass_position``, ``mass_velocity``, ``cart_position`` (world [x, y]), ``cart_velocity`` (m/s),
  ``tether_points`` ``[N_LINKS + 1, 2]`` (pivot, joints, end of the chain on the mass surface),
  ``tether_extension`` (pivot–mass-centre distance / TETHER_LENGTH; taut ≈ ≥ TAUT_FRACTION);
* ``env_cost`` (c_env, see :mod:`lvspc_tether.cost`), ``task`` ({"goal": [x, y], "radius": r}), ``step``.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import mujoco
import numpy as np

from lvspc_tether import cost, mjcf, shapes, tasks
from lvspc_tether import geometry as g

#: (name, length) of each block of ``info["true_state"]``, in order.
TRUE_STATE_LAYOUT: tuple[tuple[str, int], ...] = (
    ("qpos", 1 + g.N_LINKS),  # slider x, then the N_LINKS hinge angles (rad, about MuJoCo +y)
    ("qvel", 1 + g.N_LINKS),
    ("mass_position", 2),
    ("mass_velocity", 2),
    ("cart_position", 2),
)
TRUE_STATE_DIM = sum(n for _, n in TRUE_STATE_LAYOUT)

COLLISION = "tether_collision"
CART_COLLISION = "cart_collision"
EVENT_NAMES = ("goal_reached", COLLISION, CART_COLLISION, "off_screen")


def diverged(data: mujoco.MjData) -> bool:
    """MuJoCo's integration blew up: it reported a bad acceleration, or the state is no longer finite."""
    return data.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0 or not np.all(np.isfinite(data.qpos))


def unpack_true_state(state: np.ndarray) -> dict[str, np.ndarray]:
    """Split ``true_state [..., TRUE_STATE_DIM]`` into its named blocks."""
    out, start = {}, 0
    for name, n in TRUE_STATE_LAYOUT:
        out[name] = state[..., start : start + n]
        start += n
    return out


class TetherEnv:
    """The tethered mass on a slider; one MuJoCo model, data and renderer per env."""

    #: A touch of the target ends the episode as a failure (False: the episode runs on; RunOnTetherEnv).
    ends_at_touch = True
    image_spec = g.IMAGE_SPEC
    action_low = np.array([-g.CONTROL_LIMIT])
    action_high = np.array([g.CONTROL_LIMIT])

    def __init__(self, max_steps: int = g.MAX_STEPS, timestep: float = g.TIMESTEP) -> None:
        """``timestep``: MuJoCo's, a whole fraction of CONTROL_DT (an older env version's keeps its runs' physics)."""
        if max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {max_steps}")
        substeps = round(g.CONTROL_DT / timestep)
        if not timestep > 0 or abs(substeps * timestep - g.CONTROL_DT) > 1e-12:
            raise ValueError(f"timestep must divide the control period {g.CONTROL_DT} s into whole substeps, got {timestep}")
        self.max_steps = max_steps
        self.substeps = substeps
        self.model = self.build_model(timestep)
        self.data = mujoco.MjData(self.model)
        self._renderer: mujoco.Renderer | None = None
        self._rng = np.random.default_rng()
        self._tether_bodies = np.array(
            [self.model.body(mjcf.link_body(i)).id for i in range(g.N_LINKS)] + [self.model.body(mjcf.MASS_BODY).id]
        )
        self._mass_site = self.model.site("mass_centre").id
        self._target_mocap = int(self.model.body(mjcf.TARGET_BODY).mocapid[0])
        self._task: tasks.Task | None = None
        self._steps = 0
        self._done = False

    # ------------------------------------------------------------------------------------ API
    def build_model(self, timestep: float) -> mujoco.MjModel:
        """This env's MuJoCo model (a variant of the rig overrides it: same bodies, other masses)."""
        return mjcf.build_model(timestep)

    def test_tasks(self) -> list[dict[str, Any]]:
        return tasks.test_tasks()

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a trial: mass hanging (small seeded bend) under a seeded cart position, target of the task.

        ``options``: ``"task"`` (a dict as in :mod:`lvspc_tether.tasks`; default: drawn from the seed) and
        ``"init_cart_x"`` (the cart's start, for scripted tests and benchmarks; default: drawn from the seed,
        clear of the target).
        """
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        options = dict(options or {})
        task = tasks.Task.from_dict(options["task"]) if options.get("task") is not None else tasks.sample_task(self._rng)
        if options.get("init_cart_x") is not None:
            cart_x = float(options["init_cart_x"])
            if not g.SLIDER_RANGE[0] <= cart_x <= g.SLIDER_RANGE[1]:
                raise ValueError(f"init_cart_x {cart_x} is outside the slider range {g.SLIDER_RANGE}")
        else:
            cart_x = tasks.sample_initial_cart_x(self._rng, task)
        angles = self._rng.normal(0.0, g.INIT_ANGLE_STD, size=g.N_LINKS)

        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        d.qpos[0] = cart_x
        d.qpos[1:] = angles
        d.mocap_pos[self._target_mocap] = [task.goal[0], 0.3, task.goal[1]]
        mujoco.mj_forward(m, d)
        self._task = task
        self._steps = 0
        self._done = False
        # the sampler never starts in an event; a hand-made task may, and info says so truthfully
        goal = np.asarray(task.goal)
        events = {
            "goal_reached": bool(shapes.goal_reached(self._mass(), goal, task.radius)),
            COLLISION: bool(shapes.tether_hits_target(self._tether_points(), goal, task.radius)),
            CART_COLLISION: bool(shapes.cart_hits_target(self._cart(), goal, task.radius)),
            "off_screen": bool(shapes.off_screen(self._mass())),
        }
        return self._observe(), self._info(events)

    def step(self, action: np.ndarray | float) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply u (clipped to [-1, 1]; force FORCE_GEAR·u N on the slider) for one control period."""
        if self._task is None or self._done:
            raise RuntimeError("call reset() before step(): the episode has not started or has ended")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != (1,) or not np.all(np.isfinite(a)):
            raise ValueError(f"action must be one finite number (shape (1,)), got {action!r}")
        m, d = self.model, self.data
        d.ctrl[0] = float(np.clip(a[0], -g.CONTROL_LIMIT, g.CONTROL_LIMIT))
        goal = np.asarray(self._task.goal)
        events = {name: False for name in EVENT_NAMES}
        for _ in range(self.substeps):
            mujoco.mj_step(m, d)
            events[COLLISION] |= bool(shapes.tether_hits_target(self._tether_points(), goal, self._task.radius))
            events[CART_COLLISION] |= bool(shapes.cart_hits_target(self._cart(), goal, self._task.radius))
            if self.ends_at_touch and (events[COLLISION] or events[CART_COLLISION]):
                break
            if shapes.goal_reached(self._mass(), goal, self._task.radius):
                events["goal_reached"] = True
                break
        if diverged(d):
            self._done = True
            raise RuntimeError(
                f"MuJoCo became unstable at step {self._steps + 1} (t = {d.time:.3f} s); "
                f"the tether model's {self.model.opt.timestep * 1e3:g} ms timestep is too coarse for this motion"
            )
        events["off_screen"] = bool(shapes.off_screen(self._mass()))
        self._steps += 1
        terminated = events["goal_reached"] or (self.ends_at_touch and (events[COLLISION] or events[CART_COLLISION]))
        truncated = not terminated and self._steps >= self.max_steps
        self._done = terminated or truncated
        info = self._info(events)
        return self._observe(), -info["env_cost"], terminated, truncated, info

    def render(self) -> np.ndarray:
        """The current camera image, float32 ``[1, 64, 64]``."""
        return self._observe()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    # ------------------------------------------------------------------------------------ internals
    def _mass(self) -> np.ndarray:
        return self.data.site_xpos[self._mass_site][[0, 2]].copy()

    def _cart(self) -> np.ndarray:
        return np.array([self.data.qpos[0], g.RAIL_Y])

    def _tether_points(self) -> np.ndarray:
        return self.data.xpos[self._tether_bodies][:, [0, 2]]

    def _mass_velocity(self) -> np.ndarray:
        vel = np.zeros(6)
        mujoco.mj_objectVelocity(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self._mass_site, vel, 0)
        return vel[[3, 5]]  # linear part, MuJoCo (x, z) = world (x, y)

    def _observe(self) -> np.ndarray:
        if self._renderer is None:
            self._renderer = mujoco.Renderer(self.model, g.IMAGE_SIZE, g.IMAGE_SIZE)
        self._renderer.update_scene(self.data, camera=g.CAMERA)
        rgb = self._renderer.render()
        gray = rgb.astype(np.float32) @ np.asarray(g.LUMA_WEIGHTS, dtype=np.float32)
        return np.clip(gray / 255.0, 0.0, 1.0)[None]

    def _info(self, events: dict[str, bool]) -> dict[str, Any]:
        assert self._task is not None
        d = self.data
        mass, mass_vel = self._mass(), self._mass_velocity()
        cart = self._cart()
        points = self._tether_points().copy()
        true_state = np.concatenate([d.qpos, d.qvel, mass, mass_vel, cart]).astype(np.float64)
        touched = events[COLLISION] or events[CART_COLLISION]
        c_env = cost.env_cost(mass, cart, points, self._task, reached_before=False, touched=touched)
        failure = next((e for e in (COLLISION, CART_COLLISION) if events[e]), None) if self.ends_at_touch else None
        return {
            "goal_reached": events["goal_reached"],
            "failed": failure is not None,
            "failure_reason": failure,
            "events": dict(events),
            "true_state": true_state,
            "env_cost": float(c_env),
            "task": self._task.to_dict(),
            "mass_position": mass,
            "mass_velocity": mass_vel,
            "cart_position": cart,
            "cart_velocity": float(d.qvel[0]),
            "tether_points": points,
            "tether_extension": float(np.linalg.norm(mass - points[0]) / g.TETHER_LENGTH),
            "step": self._steps,
        }


class RunOnTetherEnv(TetherEnv):
    """The tether task with the paper's episodes: they end only at the goal or the time limit, and a touch
    costs ``COLLISION_WEIGHT`` for every step in which it happens (the paper's per-step checkCollision)
    instead of ending the episode. The target is no physical obstacle, so the tether passes through it.

    Why it exists: the paper's text describes such episodes (it does not say whether a success may touch),
    and an RL agent learns a different task when a touch ends the episode (docs/results/baselines.md).
    Success counts the goal, touched on the way or not.
    """

    ends_at_touch = False
