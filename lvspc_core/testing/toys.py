"""Small, correct components of every kind, for tests, docs and plugin authors.

They are deliberately tiny (a 1-D double integrator seen as a dot in a 16×16 image) so that the contract
suite runs on them in well under a second, yet they are real implementations of each contract: the core's
tests break them one way at a time to prove that each check can fail, and ``docs/plugin-guide.md`` builds a
plugin from them.

``ToyPlugin`` registers all four through the public hooks, exactly as an installed plugin would::

    from lvspc_core.contracts.registry import Provider, load_plugins
    registry = load_plugins(entry_points=[], extra=[(ToyPlugin(), Provider("toy", "toy", "0", "toy"))])
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import casadi
import numpy as np
import torch

from lvspc_core.contracts.hookspecs import hookimpl
from lvspc_core.contracts.specs import EnvSpec, ImageSpec, Parameter, RendererSpec, SimpleModel, TaskCostSpec, TaskTerms

TOY_MODEL = "toy_integrator"
TOY_RENDERER = "toy_dot"
TOY_ENV = "toy_track"
TOY_CAMERA = "toy_cam"
TOY_IMAGE = ImageSpec(height=16, width=16)
#: The world interval [−X_LIMIT, X_LIMIT] spans the image width.
X_LIMIT = 2.0
SPEED_LIMIT = 2.0
TOY_DT = 0.1


# --------------------------------------------------------------------------------------------- model


def toy_dynamics(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
    """Damped double integrator, semi-implicit Euler: v' = v + dt (u/m − b v), x' = x + dt v'."""
    mass, damping = rho[0], rho[1]
    v_next = z[1] + TOY_DT * (u[0] / mass - damping * z[1])
    return casadi.vertcat(z[0] + TOY_DT * v_next, v_next)


def toy_sample_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """States inside the camera's view, moving at moderate speed."""
    x = rng.uniform(-0.8 * X_LIMIT, 0.8 * X_LIMIT, size=count)
    v = rng.uniform(-SPEED_LIMIT, SPEED_LIMIT, size=count)
    return np.stack([x, v], axis=-1)


def toy_sample_rollout_inputs(rng: np.random.Generator, count: int, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """Initial states [count, 2] and uniformly random pushes [count, steps, 1] within the control bounds."""
    return toy_sample_states(rng, count), rng.uniform(-1.0, 1.0, size=(count, steps, 1))


def toy_model() -> SimpleModel:
    """A 2-state double integrator; only the position is observed (y = z[:1])."""
    return SimpleModel(
        name=TOY_MODEL,
        state_names=("x", "v"),
        observation_dim=1,
        control_names=("force",),
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=(
            Parameter("mass", 1.0, 0.5, 2.0, "kg"),
            Parameter("damping", 0.1, 0.0, 1.0, "1/s"),
        ),
        dt=TOY_DT,
        dynamics=toy_dynamics,
        sample_states=toy_sample_states,
        sample_rollout_inputs=toy_sample_rollout_inputs,
        description="1-D damped double integrator (toy)",
    )


# --------------------------------------------------------------------------------------------- renderer


def draw_dots(x: np.ndarray, radius: np.ndarray, brightness: np.ndarray, background: np.ndarray) -> np.ndarray:
    """Gaussian dots at world positions ``x [B]`` on a grey background: ``float32 [B, 1, H, W]`` in [0, 1]."""
    cols = (np.arange(TOY_IMAGE.width) + 0.5) / TOY_IMAGE.width * 2 * X_LIMIT - X_LIMIT
    rows = (np.arange(TOY_IMAGE.height) + 0.5) / TOY_IMAGE.height * 2 * X_LIMIT - X_LIMIT
    dx = cols[None, None, :] - x[:, None, None]
    dy = rows[None, :, None]
    dot = np.exp(-(dx**2 + dy**2) / (2 * radius[:, None, None] ** 2))
    img = background[:, None, None] + (brightness[:, None, None] - background[:, None, None]) * dot
    return np.clip(img, 0.0, 1.0)[:, None].astype(np.float32)


class ToyDotRenderer:
    """Draws the integrator's position as a dot; appearance randomizes size, contrast and pixel noise."""

    image_spec: ImageSpec = TOY_IMAGE

    def sample_appearance(self, rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
        return {
            "radius": rng.uniform(0.15, 0.4, size=count),
            "brightness": rng.uniform(0.7, 1.0, size=count),
            "background": rng.uniform(0.0, 0.3, size=count),
            "noise": rng.normal(0.0, 0.02, size=(count, *TOY_IMAGE.shape)),
        }

    def render(self, states: np.ndarray, appearance: Mapping[str, np.ndarray]) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        img = draw_dots(states[:, 0], appearance["radius"], appearance["brightness"], appearance["background"])
        return np.clip(img + appearance["noise"], 0.0, 1.0).astype(np.float32)


def toy_renderer_spec() -> RendererSpec:
    return RendererSpec(
        name=TOY_RENDERER,
        model=TOY_MODEL,
        camera=TOY_CAMERA,
        image_spec=TOY_IMAGE,
        factory=ToyDotRenderer,
        description="a dot at the integrator's position (toy)",
    )


# --------------------------------------------------------------------------------------------- environment

#: The toy env's "true" mass differs from the model's nominal one, as a real system would.
TRUE_MASS = 1.3
TRUE_DAMPING = 0.25


class ToyTrackEnv:
    """Push a point mass to a goal position, observed as a dot: the complex system of the toys.

    Its true dynamics are the integrator's with other parameters plus a drag, so the simple model is wrong
    in a learnable way. Actions outside the bounds are clipped.
    """

    image_spec: ImageSpec = TOY_IMAGE
    max_steps: int = 30

    def __init__(self) -> None:
        self.action_low = np.array([-1.0])
        self.action_high = np.array([1.0])
        self._state = np.zeros(2)
        self._task: dict[str, Any] = self.test_tasks()[0]
        self._steps = 0
        self._reached = False
        self._closed = False

    def test_tasks(self) -> list[dict[str, Any]]:
        return [{"goal": [1.0], "start": [-1.0, 0.0]}, {"goal": [-1.2], "start": [0.5, 0.0]}]

    def _observe(self) -> np.ndarray:
        one = np.ones(1)
        return draw_dots(self._state[:1], 0.3 * one, 0.9 * one, 0.1 * one)[0]

    def _info(self) -> dict[str, Any]:
        distance = abs(float(self._state[0]) - float(self._task["goal"][0]))
        goal_reached = distance < 0.1
        self._reached = self._reached or goal_reached
        off_screen = abs(float(self._state[0])) > X_LIMIT
        return {
            "goal_reached": goal_reached,
            "failed": off_screen,
            "failure_reason": "off_screen" if off_screen else None,
            "events": {"goal_reached": goal_reached, "off_screen": off_screen},
            "true_state": self._state.copy(),
            "env_cost": 0.0 if self._reached else distance,
            "task": dict(self._task),
        }

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        rng = np.random.default_rng(seed)
        task = (options or {}).get("task")
        if task is None:
            task = {"goal": [float(rng.uniform(-1.5, 1.5))], "start": [float(rng.uniform(-1.5, 1.5)), 0.0]}
        self._task = {"goal": list(task["goal"]), "start": list(task["start"])}
        self._state = np.array(self._task["start"], dtype=np.float64) + rng.normal(0.0, 0.01, size=2)
        self._steps = 0
        self._reached = False
        return self._observe(), self._info()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(1), self.action_low, self.action_high)
        x, v = self._state
        v = v + TOY_DT * (a[0] / TRUE_MASS - TRUE_DAMPING * v - 0.05 * v * abs(v))
        self._state = np.array([x + TOY_DT * v, v])
        self._steps += 1
        info = self._info()
        terminated = bool(info["failed"])
        truncated = self._steps >= self.max_steps
        return self._observe(), -float(info["env_cost"]), terminated, truncated, info

    def close(self) -> None:
        self._closed = True


def toy_env_spec() -> EnvSpec:
    return EnvSpec(
        name=TOY_ENV,
        camera=TOY_CAMERA,
        image_spec=TOY_IMAGE,
        control_dim=1,
        max_steps=ToyTrackEnv.max_steps,
        factory=ToyTrackEnv,
        description="push a point mass to a goal (toy)",
    )


# --------------------------------------------------------------------------------------------- cost

GOAL_TOLERANCE = 0.1


class ToyTrackCost:
    """The toy task's term: δ_g·|x_t − goal| (the core adds β‖σᶻ‖ and the sum), reached within GOAL_TOLERANCE."""

    def __init__(self, task: Mapping[str, Any], device: torch.device, dtype: torch.dtype) -> None:
        self.goal = torch.as_tensor(float(task["goal"][0]), device=device, dtype=dtype)
        self.device, self.dtype = device, dtype

    def reached(self, z: torch.Tensor) -> torch.Tensor:
        return (z[..., 0] - self.goal).abs() < GOAL_TOLERANCE

    def goal_state(self) -> torch.Tensor:
        return torch.stack([self.goal, torch.zeros_like(self.goal)])

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={"goal": (z[..., 0] - self.goal).abs()})


def toy_cost_spec() -> TaskCostSpec:
    return TaskCostSpec(
        env=TOY_ENV,
        model=TOY_MODEL,
        factory=ToyTrackCost,
        beta_max=1.0,
        description="distance to goal with goal memory, plus β·σ (toy)",
    )


# --------------------------------------------------------------------------------------------- plugin


class ToyPlugin:
    """All four toys through the public hooks (register an instance, or use it as an entry point target)."""

    @hookimpl
    def lvspc_register_models(self) -> list[SimpleModel]:
        return [toy_model()]

    @hookimpl
    def lvspc_register_renderers(self) -> list[RendererSpec]:
        return [toy_renderer_spec()]

    @hookimpl
    def lvspc_register_envs(self) -> list[EnvSpec]:
        return [toy_env_spec()]

    @hookimpl
    def lvspc_register_costs(self) -> list[TaskCostSpec]:
        return [toy_cost_spec()]


# --------------------------------------------------------------------------------------------- a wrong model

TOY_SPRING_MODEL = "toy_spring"
TOY_SPRING_RENDERER = "toy_spring_dot"


def toy_spring_dynamics(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
    """The integrator with a spring to x = 0 that the toy env does not have: v' = v + dt (u/m − k x)."""
    mass, stiffness = rho[0], rho[1]
    v_next = z[1] + TOY_DT * (u[0] / mass - stiffness * z[0])
    return casadi.vertcat(z[0] + TOY_DT * v_next, v_next)


def toy_spring_model() -> SimpleModel:
    """A wrong simple model of the toy env (a spring of at least 3 N/m), seen through the same dot renderer:
    what ``lvspc select`` must rank below :func:`toy_model`."""
    return SimpleModel(
        name=TOY_SPRING_MODEL,
        state_names=("x", "v"),
        observation_dim=1,
        control_names=("force",),
        control_lower=(-1.0,),
        control_upper=(1.0,),
        parameters=(Parameter("mass", 1.0, 0.5, 2.0, "kg"), Parameter("stiffness", 5.0, 3.0, 10.0, "N/m")),
        dt=TOY_DT,
        dynamics=toy_spring_dynamics,
        sample_states=toy_sample_states,
        sample_rollout_inputs=toy_sample_rollout_inputs,
        description="1-D mass on a spring (toy; wrong for toy_track)",
    )


class ToySpringPlugin:
    """The wrong toy model with a renderer and a cost for the toy env; register it beside :class:`ToyPlugin`."""

    @hookimpl
    def lvspc_register_models(self) -> list[SimpleModel]:
        return [toy_spring_model()]

    @hookimpl
    def lvspc_register_renderers(self) -> list[RendererSpec]:
        return [
            RendererSpec(TOY_SPRING_RENDERER, TOY_SPRING_MODEL, TOY_CAMERA, TOY_IMAGE, ToyDotRenderer, "the toy dot, for the spring model")
        ]

    @hookimpl
    def lvspc_register_costs(self) -> list[TaskCostSpec]:
        return [TaskCostSpec(env=TOY_ENV, model=TOY_SPRING_MODEL, factory=ToyTrackCost, beta_max=1.0, description="the toy cost, for the spring model")]


#: An instance, for entry points (``toy = "lvspc_core.testing.toys:TOY_PLUGIN"``) and ``check_plugin``.
TOY_PLUGIN = ToyPlugin()
