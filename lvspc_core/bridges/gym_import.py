"""An existing Gymnasium simulator as an lvspc complex env: :class:`GymnasiumEnv`.

Most complex systems already exist as Gymnasium envs that render ``rgb_array`` frames (Gymnasium's MuJoCo
envs, classic control, third-party packages). What lvspc needs on top is task knowledge the simulator does
not have: the fixed test tasks, how a task's episode starts, when its goal is reached or it fails, and the
true-state cost. :class:`GymnasiumEnv` takes those as plain functions and supplies the rest of the
:class:`~lvspc_core.contracts.specs.ComplexEnv` contract: frames converted to the declared image spec
(:func:`frames_to_images`), clipped actions, seeded resets, the time limit and every key of
:data:`~lvspc_core.contracts.specs.REQUIRED_INFO_KEYS`.

Gymnasium is not imported here: any object with Gymnasium's ``reset``/``step``/``render``/``close`` and a
``Box`` ``action_space`` works.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Mapping, Sequence
from typing import Any, Protocol

import numpy as np
import torch
import torch.nn.functional as F

from lvspc_core.contracts.specs import ImageSpec

#: ITU-R BT.601 luma weights of R, G, B: the grayscale of an RGB frame.
LUMA = (0.299, 0.587, 0.114)

Task = Mapping[str, Any]


class GymEnvLike(Protocol):
    """What :class:`GymnasiumEnv` uses of a ``gymnasium.Env`` made with ``render_mode="rgb_array"``."""

    action_space: Any  # a gymnasium.spaces.Box: ``low``, ``high``, ``shape``, ``dtype``

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> tuple[Any, dict[str, Any]]: ...

    def step(self, action: np.ndarray) -> tuple[Any, float, bool, bool, dict[str, Any]]: ...

    def render(self) -> Any: ...

    def close(self) -> None: ...


def frames_to_images(frames: np.ndarray, spec: ImageSpec) -> np.ndarray:
    """RGB frames ``uint8 [..., h, w, 3]`` → images ``float32 [..., C, H, W]`` of ``spec``, in ``[low, high]``.

    One channel is the BT.601 luma, three keep RGB. Shrinking averages the source pixels each output pixel
    covers (area interpolation, so thin objects fade instead of vanishing between samples); enlarging is
    bilinear. Rendering at the spec's size in the first place (Gymnasium's MuJoCo envs take ``width`` and
    ``height``) skips the resize and is the sharpest. Renderers may call this too, to match their env exactly.

    Large frames (``Pendulum-v1`` renders 500×500) are the cost: the luma is taken on the frames as they come
    (channels last, one pass) and the scaling to ``[low, high]`` on the small result: a 500×500 → 64×64 frame
    takes 2–4× less than converting the whole frame channels first (``docs/performance.md``, *Frames to images*).
    """
    frames = np.asarray(frames)
    if frames.ndim < 3 or frames.shape[-1] != 3:
        raise ValueError(f"expected RGB frames [..., height, width, 3], got shape {frames.shape}")
    if spec.channels not in (1, 3):
        raise ValueError(
            f"an RGB frame gives 1 (grayscale) or 3 (RGB) channels, but the image spec has {spec.channels} "
            f"(streams {spec.streams}); declare ImageSpec(streams=(1,)) or ImageSpec(streams=(3,), stream_names=('rgb',))"
        )
    lead = frames.shape[:-3]
    x = torch.from_numpy(np.ascontiguousarray(frames.reshape(-1, *frames.shape[-3:]))).to(torch.float32)  # [B, h, w, 3]
    if spec.channels == 1:
        x = torch.tensordot(x, torch.tensor(LUMA, dtype=x.dtype), dims=([-1], [0])).unsqueeze(1)  # [B, 1, h, w]
    else:
        x = x.permute(0, 3, 1, 2).contiguous()  # [B, 3, h, w]
    h, w = x.shape[-2:]
    size = (spec.height, spec.width)
    if (h, w) != size:
        shrink = spec.height <= h and spec.width <= w
        x = F.interpolate(x, size=size, mode="area") if shrink else F.interpolate(x, size=size, mode="bilinear", align_corners=False)
    x = (spec.low + (spec.high - spec.low) / 255.0 * x).clamp(spec.low, spec.high)
    return x.numpy().astype(np.float32, copy=False).reshape(*lead, spec.channels, *size)


class GymnasiumEnv:
    """A Gymnasium env rendering ``rgb_array`` frames, seen by lvspc as a complex env (image observations).

    ``env``: the Gymnasium env (``gymnasium.make(ID, render_mode="rgb_array", width=W, height=H)``); this
    object owns it and closes it. ``tasks``: the fixed, JSON-able test tasks. ``state(env)``: the true state,
    in the simple model's world frame (``info["true_state"]``, for evaluation only). ``start(env, task, rng)``:
    put the simulator at the task's start, after Gymnasium's own seeded reset (``rng`` is seeded from the same
    seed, for start noise). ``goal(state, task)``: the goal rule. ``failures``: named failure rules
    ``(state, task) -> bool``; the first that holds fails the episode under its name. ``cost(state, task)``:
    the true-state cost, ``info["env_cost"]`` (reward = −cost). ``sample_task(rng)``: the task of a reset
    without one (training episodes); by default one of ``tasks``, drawn from the seed. ``hold_steps``: the goal
    is reached once its rule has held on that many consecutive observations, the reset's included (1: as soon
    as it holds), for goals such as "keep the pole upright for 50 steps".

    The wrapped env's own ``terminated`` fails the episode as ``"terminated"`` unless the goal is reached at
    that step (write a failure rule to give the event a better name); its ``truncated`` and ``max_steps`` end
    the episode as the time limit. Actions are clipped to ``action_space`` (or ``action_low``/``action_high``).
    """

    def __init__(
        self,
        env: GymEnvLike,
        *,
        image_spec: ImageSpec,
        max_steps: int,
        tasks: Sequence[Task],
        state: Callable[[Any], np.ndarray],
        start: Callable[[Any, Task, np.random.Generator], None],
        goal: Callable[[np.ndarray, Task], bool],
        cost: Callable[[np.ndarray, Task], float],
        failures: Mapping[str, Callable[[np.ndarray, Task], bool]] | None = None,
        sample_task: Callable[[np.random.Generator], dict[str, Any]] | None = None,
        action_low: Sequence[float] | None = None,
        action_high: Sequence[float] | None = None,
        hold_steps: int = 1,
    ) -> None:
        if hold_steps < 1:
            raise ValueError(f"hold_steps must be at least 1 (1: the goal is reached when it first holds), got {hold_steps}")
        if not tasks:
            raise ValueError("GymnasiumEnv needs at least one test task (tasks=[{...}, ...])")
        if "goal_reached" in (failures or {}):
            raise ValueError("a failure rule cannot be named 'goal_reached': that event is the goal rule's")
        self.env = env
        self.image_spec = image_spec
        self.max_steps = int(max_steps)
        space = env.action_space
        self._action_dtype = np.dtype(getattr(space, "dtype", np.float64))
        self._action_shape = tuple(space.shape)
        self.action_low = np.asarray(space.low if action_low is None else action_low, dtype=np.float64).reshape(-1)
        self.action_high = np.asarray(space.high if action_high is None else action_high, dtype=np.float64).reshape(-1)
        self._tasks = [copy.deepcopy(dict(t)) for t in tasks]
        self._state, self._start, self._goal, self._cost = state, start, goal, cost
        self._failures = dict(failures or {})
        self._sample_task = sample_task
        self.hold_steps = int(hold_steps)
        self._task: dict[str, Any] = self._tasks[0]
        self._steps = 0
        self._held = 0  # consecutive observations, the reset's included, at which the goal rule held
        self._closed = False

    def test_tasks(self) -> list[dict[str, Any]]:
        return copy.deepcopy(self._tasks)

    def _observe(self) -> np.ndarray:
        frame = self.env.render()
        if frame is None:
            raise ValueError("the Gymnasium env rendered nothing: make it with render_mode='rgb_array'")
        return frames_to_images(np.asarray(frame), self.image_spec)

    def _info(self, terminated: bool) -> dict[str, Any]:
        state = np.array(self._state(self.env), dtype=np.float64).reshape(-1)
        self._held = self._held + 1 if self._goal(state, self._task) else 0
        reached = self._held >= self.hold_steps
        events = {"goal_reached": reached, **{name: bool(rule(state, self._task)) for name, rule in self._failures.items()}}
        reason = next((name for name in self._failures if events[name]), None)
        if reason is None and terminated and not reached:
            reason = "terminated"
        events["terminated"] = terminated
        return {
            "goal_reached": reached,
            "failed": reason is not None,
            "failure_reason": reason,
            "events": events,
            "true_state": state,
            "env_cost": float(self._cost(state, self._task)),
            "task": copy.deepcopy(self._task),
        }

    def reset(self, *, seed: int | None = None, options: Mapping[str, Any] | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        rng = np.random.default_rng(seed)
        task = (options or {}).get("task")
        if task is None:
            task = self._sample_task(rng) if self._sample_task else self._tasks[int(rng.integers(len(self._tasks)))]
        self._task = copy.deepcopy(dict(task))
        self.env.reset(seed=seed)
        self._start(self.env, self._task, rng)
        self._steps = self._held = 0
        return self._observe(), self._info(terminated=False)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(-1), self.action_low, self.action_high)
        _, _, terminated, truncated, _ = self.env.step(a.astype(self._action_dtype).reshape(self._action_shape))
        self._steps += 1
        info = self._info(terminated=bool(terminated))
        truncated = bool(truncated) or self._steps >= self.max_steps
        return self._observe(), -info["env_cost"], bool(terminated) or info["failed"], truncated, info

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.env.close()
