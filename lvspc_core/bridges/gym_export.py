"""The Gymnasium bridge: every installed complex env, and the simple system of a pairing, as ``gymnasium.Env``.

:func:`register_envs` registers ``lvspc/<env>-v<version>`` for every env of a registry and
``lvspc/simple-<model>-<env>-v0`` for every (env, model) pair with a task cost. Importing this module
discovers nothing; importing :mod:`lvspc_core.bridges.gym_register` registers the installed plugins' envs, and
Gymnasium 1.x imports the module named before a colon in an id, so a script that never imports lvspc writes::

    env = gymnasium.make("lvspc_core.bridges.gym_register:lvspc/tether-v2")

Registration stores string entry points (``"lvspc_core.bridges.gym_export:make_env"``): it reads the plugins'
specs but builds no simulator; ``gymnasium.make`` builds one.

What an agent sees (the paper's baselines get the same): the env's image as ``uint8 [C, H, W]`` (the rope's
RGBD as 4 channels), a float32 action Box from the env's bounds, a reward from ``info["env_cost"]`` (the
env's true cost, δ_g memory included; below), ``terminated`` on the goal, a failure or the env's own end,
``truncated`` at the time limit, the env's ``info`` unchanged. ``reset(seed=s, options={"task": t})`` starts test task ``t``
exactly as :func:`lvspc_core.algorithm.evaluate` does.

The reward follows ``reward_mode`` (:mod:`lvspc_core.bridges.rewards`): by default ``bounded-v1``, ``-c / (1 + |c|)``
per step and ``-max_steps`` once at a failure. The paper's episodes end only at the goal or the time limit; an
episode cut short at a collision and charged once would cost an RL agent less than one that keeps trying (on
the tethered mass: 38 on average, against 40 for a success and 163 for a time limit), so a failure is charged
more than any episode without one can cost (docs/results/baselines.md).

:class:`SimpleSystemEnv` is the simple model seen the same way, for pre-training (``--pretrain-on``): its
dynamics at nominal ρ, drawn by the pairing's renderer (one sampled appearance per episode), tasks drawn
by the complex env's own reset, the reward of the pairing's task cost ``c`` on the true simple state (σ = 0,
β = 0) by the same ``reward_mode``, the goal by the cost's ``reached``. Its spaces equal the complex env's, so
an agent trained on it continues on the complex env unchanged.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from lvspc_core.bridges.rewards import DEFAULT_REWARD_MODE, RewardMode, checked_reward_mode, reward
from lvspc_core.contracts.registry import Registry, load_plugins
from lvspc_core.contracts.specs import ComplexEnv, EnvSpec, ImageSpec, Pairing
from lvspc_core.control.cost import build_cost

NAMESPACE = "lvspc"
#: Redraws of a simple start state that is already inside the goal region before giving up.
START_REDRAWS = 100


def env_id(spec: EnvSpec) -> str:
    """``lvspc/<env>-v<version>``: the spec's ``version`` where it has one, else 0."""
    return f"{NAMESPACE}/{spec.name}-v{int(getattr(spec, 'version', 0))}"


def simple_env_id(model: str, spec: EnvSpec) -> str:
    """``lvspc/simple-<model>-<env>-v<version>``: the env's version, since its tasks are the simple system's."""
    return f"{NAMESPACE}/simple-{model}-{spec.name}-v{int(getattr(spec, 'version', 0))}"


def to_uint8(image: np.ndarray, spec: ImageSpec) -> np.ndarray:
    """``float32 [C, H, W]`` in ``[spec.low, spec.high]`` → ``uint8 [C, H, W]`` in ``[0, 255]``."""
    scaled = (np.asarray(image, dtype=np.float32) - spec.low) * (255.0 / (spec.high - spec.low))
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)


def _spaces(image: ImageSpec, low: np.ndarray, high: np.ndarray) -> tuple[spaces.Box, spaces.Box]:
    observation = spaces.Box(0, 255, shape=image.shape, dtype=np.uint8)
    action = spaces.Box(np.asarray(low, dtype=np.float32), np.asarray(high, dtype=np.float32), dtype=np.float32)
    return observation, action


def _checked_action(action: Any, space: spaces.Box) -> np.ndarray:
    a = np.asarray(action, dtype=np.float64).reshape(-1)
    if a.shape != space.shape:
        raise ValueError(f"action must have shape {space.shape}, got {np.shape(action)}")
    return np.clip(a, space.low, space.high)


def time_limit(env_limit: int, max_steps: int | None) -> int:
    """The episode's time limit: the env's, or ``max_steps`` where that is shorter (it never lengthens it)."""
    if max_steps is None:
        return env_limit
    if type(max_steps) is not int or max_steps < 1:
        raise ValueError(f"max_steps must be an int >= 1 (or None for the env's {env_limit}), got {max_steps!r}")
    return min(env_limit, max_steps)


def _task_option(options: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """``options`` as a dict, after checking that its ``task`` (if any) is a task dict."""
    if not options:
        return None
    task = options.get("task")
    if task is not None and not isinstance(task, Mapping):
        raise ValueError(
            f"options['task'] must be a task dict such as env.unwrapped.env.test_tasks()[i], got {task!r}"
        )
    return dict(options)


class LvspcEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """One lvspc complex env behind the Gymnasium API (see the module docstring for what it exposes).

    ``max_steps`` shortens the env's time limit (a harness preset's ``max_steps``); it never lengthens it.
    ``reward_mode`` chooses the reward (:mod:`lvspc_core.bridges.rewards`).
    """

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, spec: EnvSpec, max_steps: int | None = None, reward_mode: RewardMode = DEFAULT_REWARD_MODE) -> None:
        self.lvspc_spec = spec
        self.max_steps = time_limit(spec.max_steps, max_steps)
        self.reward_mode = checked_reward_mode(reward_mode)
        self.env: ComplexEnv = spec.factory()
        self.observation_space, self.action_space = _spaces(spec.image_spec, self.env.action_low, self.env.action_high)
        self._steps = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start an episode (``options`` go to the env as they are); without a seed, the next one is drawn from
        the generator a seeded reset set."""
        super().reset(seed=seed)
        env_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        obs, info = self.env.reset(seed=env_seed, options=_task_option(options))
        self._steps = 0
        return to_uint8(obs, self.lvspc_spec.image_spec), info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, _, terminated, truncated, info = self.env.step(_checked_action(action, self.action_space))
        self._steps += 1
        ended = bool(terminated or info["goal_reached"] or info["failed"])
        truncated = not ended and (bool(truncated) or self._steps >= self.max_steps)
        r = reward(info, self._steps, self.max_steps, self.reward_mode)
        return to_uint8(obs, self.lvspc_spec.image_spec), r, ended, truncated, info

    def close(self) -> None:
        self.env.close()


class SimpleSystemEnv(gymnasium.Env[np.ndarray, np.ndarray]):
    """The pairing's simple model as a Gymnasium env with the complex env's spaces (module docstring)."""

    metadata: dict[str, Any] = {"render_modes": []}

    def __init__(self, pairing: Pairing, max_steps: int | None = None, reward_mode: RewardMode = DEFAULT_REWARD_MODE) -> None:
        import torch

        from lvspc_core.symbolic import SymbolicDynamics

        self.max_steps = time_limit(pairing.env.max_steps, max_steps)
        self.reward_mode = checked_reward_mode(reward_mode)
        self.pairing = pairing
        self.model = pairing.model
        self.dynamics = SymbolicDynamics.from_model(self.model)
        self.rho = torch.as_tensor(self.model.nominal_parameters, dtype=torch.float64)
        self.renderer = pairing.renderer.factory()
        self.tasks_from: ComplexEnv = pairing.env.factory()  # draws each episode's task as the complex env would
        self.observation_space, self.action_space = _spaces(
            pairing.env.image_spec, self.tasks_from.action_low, self.tasks_from.action_high
        )
        self._z = np.zeros(self.model.state_dim)
        self._appearance: Mapping[str, np.ndarray] = {}
        self._cost: Any = None
        self._task: dict[str, Any] = {}
        self._steps = 0

    def _observe(self) -> np.ndarray:
        image = self.renderer.render(self._z[None], self._appearance)[0]
        return to_uint8(image, self.pairing.env.image_spec)

    def _assess(self, u: np.ndarray) -> tuple[float, bool]:
        """(cost, goal reached) of the current state: the task cost of a one-step trajectory, σ = 0, β = 0."""
        import torch

        z = torch.as_tensor(self._z, dtype=torch.float64).reshape(1, 1, -1)
        uu = torch.as_tensor(u, dtype=torch.float64).reshape(1, 1, -1)
        with torch.inference_mode():
            cost = float(self._cost(z, torch.zeros_like(z), uu, 0.0)[0])
            reached = bool(self._cost.reached(z)[0, 0])
        return cost, reached

    def _info(self, cost: float, reached: bool, finite: bool) -> dict[str, Any]:
        return {
            "goal_reached": reached,
            "failed": not finite,
            "failure_reason": None if finite else "non-finite simple state",
            "events": {"goal_reached": reached},
            "true_state": self._z.copy(),
            "env_cost": cost if finite else 0.0,
            "task": dict(self._task),
        }

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        import torch

        super().reset(seed=seed)
        env_seed = seed if seed is not None else int(self.np_random.integers(2**31))
        rng = np.random.default_rng(env_seed)
        task = (_task_option(options) or {}).get("task")
        if task is None:
            task = self.tasks_from.reset(seed=env_seed)[1]["task"]
        self._task = dict(task)
        self._cost = build_cost(self.pairing.cost, self._task, torch.device("cpu"), torch.float64)
        zero_u = np.zeros(self.model.control_dim)
        for _ in range(START_REDRAWS):
            self._z = np.asarray(self.model.sample_states(rng, 1), dtype=np.float64)[0]
            cost, reached = self._assess(zero_u)
            if not reached:
                break
        else:
            raise RuntimeError(
                f"{self.model.name}.sample_states drew {START_REDRAWS} starts inside the goal of task {self._task}"
            )
        self._appearance = self.renderer.sample_appearance(rng, 1)
        self._steps = 0
        return self._observe(), self._info(cost, False, True)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        import torch

        u = _checked_action(action, self.action_space)
        with torch.inference_mode():
            z = torch.as_tensor(self._z, dtype=torch.float64)[None]
            self._z = self.dynamics(z, torch.as_tensor(u)[None], self.rho)[0].numpy().copy()
        self._steps += 1
        finite = bool(np.isfinite(self._z).all())
        cost, reached = self._assess(u) if finite else (0.0, False)
        info = self._info(cost, reached, finite)
        terminated = reached or not finite
        truncated = not terminated and self._steps >= self.max_steps
        if not finite:
            self._z = np.nan_to_num(self._z, nan=0.0, posinf=0.0, neginf=0.0)  # a frame can still be drawn
        return self._observe(), reward(info, self._steps, self.max_steps, self.reward_mode), terminated, truncated, info

    def close(self) -> None:
        self.tasks_from.close()


# --------------------------------------------------------------------------------------------- registration


def _check_registered(gym_id: str | None, built: str, env: str) -> None:
    """An ``env=`` given to ``gymnasium.make`` replaces the registered one: refuse one naming another env."""
    if gym_id is not None and built != gym_id:
        raise ValueError(f"{gym_id} is not env {env!r} (that is {built}): make {built!r} instead, without env=")


def make_env(
    env: str, max_steps: int | None = None, reward_mode: RewardMode = DEFAULT_REWARD_MODE, gym_id: str | None = None
) -> LvspcEnv:
    """Gymnasium entry point of ``lvspc/<env>-vN`` (``gym_id``): the installed env ``env`` behind the bridge."""
    spec = load_plugins(strict=False).env(env)
    _check_registered(gym_id, env_id(spec), env)
    return LvspcEnv(spec, max_steps=max_steps, reward_mode=reward_mode)


def make_simple_env(
    model: str,
    env: str,
    max_steps: int | None = None,
    reward_mode: RewardMode = DEFAULT_REWARD_MODE,
    gym_id: str | None = None,
) -> SimpleSystemEnv:
    """Gymnasium entry point of ``lvspc/simple-<model>-<env>-vN`` (``gym_id``)."""
    pairing = load_plugins(strict=False).pairing(model, env)
    _check_registered(gym_id, simple_env_id(model, pairing.env), f"{model}, {env}")
    return SimpleSystemEnv(pairing, max_steps=max_steps, reward_mode=reward_mode)


def register_envs(registry: Registry) -> list[str]:
    """Register every env of ``registry`` (and each env's simple systems) with Gymnasium; returns the new ids.

    An id already registered is left as it is, so registering twice, or registering a registry that shares
    envs with the installed one, changes nothing.
    """
    added = []
    for key in registry.names("env"):  # the registry's key: the env's name, or its versioned id
        spec = registry.env(key)
        ids = [(env_id(spec), "make_env", {"env": key})]
        ids += [
            (simple_env_id(c.spec.model, spec), "make_simple_env", {"model": c.spec.model, "env": key})
            for c in registry.components["cost"].values()
            if c.spec.env == spec.name and c.spec.model in registry.components["model"]
        ]
        for gym_id, factory, kwargs in ids:
            if gym_id in gymnasium.registry:
                continue
            gymnasium.register(
                id=gym_id,
                entry_point=f"{__name__}:{factory}",
                kwargs={**kwargs, "gym_id": gym_id},
                max_episode_steps=spec.max_steps,
            )
            added.append(gym_id)
    return added

