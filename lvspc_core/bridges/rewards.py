"""The RL reward of one env step, from the env's true cost ``info["env_cost"]``: a versioned choice, recorded.

An RL baseline learns from a reward, LVSPC from a cost; the Gymnasium bridge (:mod:`lvspc_core.bridges.gym_export`) turns one
into the other by one of these modes. Each run records its mode (``reward_mode`` in config.json), so a run
resumes and reproduces with the reward it was made with, whatever the default is by then.

``bounded-v1`` (the default): a step's reward is ``-c / (1 + |c|)``, in ``(-1, 0]`` for a cost ``c >= 0``
(≈ ``-c`` near the goal, where ``c << 1``; a tether step far from the goal, ``c ≈ 2``, gives ≈ -0.67; a touch,
``c > 10``, < -0.9). A failure's step gives ``-max_steps`` (the episode's time limit), the same whenever it
happens: more than any episode without a failure can lose (each of its steps loses less than 1), so crashing
never scores, and a late crash costs what an early one does, so waiting does not pay either. Its scale is
that of the pixel-RL benchmarks CURL and PlaNet were tuned on (DeepMind Control: ``[0, 1]`` per step).

``env-v1``: ``-c``, the env's own reward with nothing added (a failure's step too, once). For envs whose cost is
already a benchmark's reward and that have no failures: DeepMind Control's (``-c`` in ``[0, 1]`` per step), where
the published scores are returns of exactly that reward.

``absorbing-v0``: ``-c``; at a failure, the step's cost for it and for each step left to ``max_steps``, as if
the system stayed where it failed. On the tethered mass that is ≈ -1,000 in one transition against ≈ -2 for
an ordinary step, and it shrinks with the steps left, so it rewards delaying a crash
(docs/results/baselines.md). Runs whose config.json names no mode were made with it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Literal, get_args

RewardMode = Literal["absorbing-v0", "bounded-v1", "env-v1"]
REWARD_MODES: tuple[str, ...] = get_args(RewardMode)
#: What new runs, and ``gymnasium.make`` without ``reward_mode``, use.
DEFAULT_REWARD_MODE: RewardMode = "bounded-v1"
#: What a run whose config.json names no mode was made with (the only reward there was then).
LEGACY_REWARD_MODE: RewardMode = "absorbing-v0"


def checked_reward_mode(mode: str) -> RewardMode:
    """``mode`` if it is one of :data:`REWARD_MODES`, else one line naming them."""
    if mode not in REWARD_MODES:
        raise ValueError(f"reward_mode must be one of {list(REWARD_MODES)}, got {mode!r}")
    return mode  # type: ignore[return-value]


def reward(info: Mapping[str, Any], steps: int, max_steps: int, mode: RewardMode) -> float:
    """The reward of the step that produced ``info``, the ``steps``-th of an episode limited to ``max_steps``."""
    cost = float(info["env_cost"])
    mode = checked_reward_mode(mode)
    if mode == "env-v1":
        return -cost
    bounded = mode == "bounded-v1"
    if info["failed"]:
        return -float(max_steps) if bounded else -cost * (1 + max(max_steps - steps, 0))
    return -cost / (1.0 + abs(cost)) if bounded else -cost
