"""A DeepMind Control Suite task as an lvspc complex env: dm_control's physics, reward, time limit and renderer.

One lvspc step is ``control_steps`` DMC control steps under one action, their rewards summed: 1 for the
literature's envs, where the agent applies its action repeat (CURL's 8 on cartpole) as CURL's ``dmc2gym``
wrapper does, and 5 for lvspc's, whose simple model plans in 0.05 s periods. Either way an episode is DMC's
1,000 control steps. The reward is the task's own, ``env_cost = -reward``, so the return an lvspc baseline
collects is the return DMC reports. The DMC task has no goal and no failure: every episode runs to the time
limit, and success rates mean nothing here (judge returns). A task is the seed of the DMC task's random
state, which draws the episode's initial state.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from dm_control import suite

from lvspc_dmc.suite import EPISODE_STEPS, TEST_SEEDS, TEST_SEEDS_END, image_spec

#: The camera dm_control's pixel wrappers (and CURL, through dmc2gym) render from.
CAMERA_ID = 0
#: |angle| below which the pole counts as upright in ``info["events"]``: cos 18° ≈ 0.95.
UPRIGHT_COSINE = 0.95


class DmcEnv:
    """``suite.load(domain, task)`` rendered at ``size``×``size`` RGB by dm_control's own (EGL) renderer,
    ``control_steps`` DMC steps per step."""

    def __init__(self, domain: str, task: str, size: int, control_steps: int = 1) -> None:
        if control_steps < 1 or EPISODE_STEPS % control_steps:
            raise ValueError(f"control_steps {control_steps} must divide DMC's {EPISODE_STEPS}-step episode")
        self.domain, self.task_name, self.size, self.control_steps = domain, task, size, control_steps
        self.max_steps = EPISODE_STEPS // control_steps
        self.image_spec = image_spec(size)
        self._env = suite.load(domain, task, task_kwargs={"random": 0})
        bounds = self._env.action_spec()
        self.action_low = np.asarray(bounds.minimum, dtype=np.float64)
        self.action_high = np.asarray(bounds.maximum, dtype=np.float64)
        self._task: dict[str, Any] = {"seed": TEST_SEEDS[0]}
        self._steps = 0

    def test_tasks(self) -> list[dict[str, Any]]:
        return [{"seed": s} for s in TEST_SEEDS]

    def _observe(self) -> np.ndarray:
        frame = self._env.physics.render(height=self.size, width=self.size, camera_id=CAMERA_ID)
        return np.ascontiguousarray(frame.transpose(2, 0, 1), dtype=np.float32) / np.float32(255.0)

    def _events(self) -> dict[str, bool]:
        physics = self._env.physics
        if self.domain == "cartpole":
            return {"upright": bool(physics.pole_angle_cosine()[0] > UPRIGHT_COSINE)}
        return {}

    def _info(self, reward: float) -> dict[str, Any]:
        return {
            "goal_reached": False,
            "failed": False,
            "failure_reason": None,
            "events": self._events(),
            "true_state": np.asarray(self._env.physics.get_state(), dtype=np.float64).copy(),
            "env_cost": -reward,
            "task": dict(self._task),
        }

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        task = (options or {}).get("task")
        if task is None:  # a training episode: its initial-state seed drawn from the episode's seed
            task = {"seed": int(np.random.default_rng(seed).integers(TEST_SEEDS_END, 2**31))}
        if not isinstance(task.get("seed"), int):
            raise ValueError(f"a {self.domain}_{self.task_name} task is {{'seed': int}}, got {dict(task)!r}")
        self._task = {"seed": task["seed"]}
        self._env.task.random.seed(task["seed"])  # what suite.load(..., task_kwargs={"random": seed}) starts with
        self._env.reset()
        self._steps = 0
        return self._observe(), self._info(float(self._env.task.get_reward(self._env.physics)))

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        u = np.clip(np.asarray(action, dtype=np.float64).reshape(self.action_low.shape), self.action_low, self.action_high)
        reward = 0.0
        for _ in range(self.control_steps):
            step = self._env.step(u)
            reward += float(step.reward)
            if step.last():
                break
        self._steps += 1
        terminated = bool(step.last() and step.discount == 0.0)  # a DMC termination (cartpole has none)
        truncated = not terminated and (step.last() or self._steps >= self.max_steps)
        return self._observe(), reward, terminated, truncated, self._info(reward)

    def close(self) -> None:
        if self._env is not None:
            self._env.close()
            self._env = None
