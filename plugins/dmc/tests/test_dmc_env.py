"""The DMC envs against dm_control itself: the same seed and actions give dm_control's own rewards, states,
frames and time limit; the bridge shows them to Gymnasium agents unchanged."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
from dm_control import suite
from gymnasium.utils.env_checker import check_env

from lvspc_core.contracts.registry import load_plugins

from lvspc_dmc.env import DmcEnv
from lvspc_dmc.suite import EPISODE_STEPS, TEST_SEEDS


def _actions(count: int, seed: int = 3) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1.0, 1.0, size=(count, 1))


def test_a_whole_episode_returns_dm_controls_own_rewards_and_ends_at_its_time_limit() -> None:
    seed, actions = TEST_SEEDS[4], _actions(EPISODE_STEPS)
    reference = suite.load("cartpole", "swingup", task_kwargs={"random": seed})
    reference.reset()
    expected = np.array([reference.step(a).reward for a in actions])
    env = DmcEnv("cartpole", "swingup", 64)
    try:
        env.reset(seed=123, options={"task": {"seed": seed}})
        rewards, truncated = [], False
        for t, a in enumerate(actions):
            _, reward, terminated, truncated, info = env.step(a)
            rewards.append(reward)
            assert not terminated and info["env_cost"] == -reward
            assert truncated == (t == EPISODE_STEPS - 1)
        np.testing.assert_array_equal(rewards, expected)
        assert 0.0 < sum(rewards) < EPISODE_STEPS  # DMC's return: the plain sum, rewards in [0, 1]
    finally:
        env.close()


def test_lvspcs_variant_sums_five_dmc_rewards_per_step_over_the_same_1000_step_episode() -> None:
    seed, actions = TEST_SEEDS[1], _actions(EPISODE_STEPS // 5)
    reference = suite.load("cartpole", "swingup", task_kwargs={"random": seed})
    reference.reset()
    expected = [sum(reference.step(a).reward for _ in range(5)) for a in actions]
    env = DmcEnv("cartpole", "swingup", 64, control_steps=5)
    try:
        env.reset(seed=0, options={"task": {"seed": seed}})
        steps = [env.step(a) for a in actions]
        assert [s[1] for s in steps] == pytest.approx(expected, abs=1e-12)
        assert [s[3] for s in steps] == [False] * (len(actions) - 1) + [True]  # truncated at DMC's step 1,000
        np.testing.assert_array_equal(steps[-1][4]["true_state"], reference.physics.get_state())
    finally:
        env.close()
    with pytest.raises(ValueError, match="must divide"):
        DmcEnv("cartpole", "swingup", 64, control_steps=3)


@pytest.mark.parametrize("task", ["swingup", "balance"])
def test_reset_and_frames_are_dm_controls_for_the_tasks_seed(task: str) -> None:
    seed, actions = TEST_SEEDS[2], _actions(20)
    reference = suite.load("cartpole", task, task_kwargs={"random": seed})
    reference.reset()
    env = DmcEnv("cartpole", task, 84)
    try:
        obs, info = env.reset(seed=0, options={"task": {"seed": seed}})
        np.testing.assert_array_equal(info["true_state"], reference.physics.get_state())
        for a in actions:
            obs, reward, _, _, info = env.step(a)
            assert reward == reference.step(a).reward
        np.testing.assert_array_equal(info["true_state"], reference.physics.get_state())
        frame = reference.physics.render(height=84, width=84, camera_id=0)
        np.testing.assert_array_equal(np.round(obs * 255).astype(np.uint8), frame.transpose(2, 0, 1))
    finally:
        env.close()


@pytest.mark.parametrize(("task", "upright_at_start"), [("swingup", False), ("balance", True)])
def test_a_smoke_episode_starts_where_the_task_says_and_earns_per_step_rewards_in_0_1(task: str, upright_at_start: bool) -> None:
    env = DmcEnv("cartpole", task, 64)
    try:
        obs, info = env.reset(seed=5)
        assert info["events"]["upright"] is upright_at_start
        frames = [obs]
        for a in _actions(30):
            obs, reward, terminated, truncated, info = env.step(a)
            assert 0.0 <= reward <= 1.0 and not (terminated or truncated)
            frames.append(obs)
        assert not np.array_equal(frames[0], frames[-1])  # the cart-pole moved in the picture
    finally:
        env.close()


def test_training_resets_draw_their_task_from_the_seed_and_never_a_test_task() -> None:
    env = DmcEnv("cartpole", "swingup", 64)
    try:
        tasks = [env.reset(seed=s)[1]["task"] for s in (0, 1, 0)]
        assert tasks[0] == tasks[2] != tasks[1]
        assert all(t["seed"] not in TEST_SEEDS for t in tasks)
        with pytest.raises(ValueError, match="task is"):
            env.reset(seed=0, options={"task": {"goal": 1.0}})
    finally:
        env.close()


@pytest.mark.parametrize("name", ["dmc_cartpole_swingup_84", "dmc_cartpole_balance"])
def test_the_gymnasium_bridge_shows_uint8_frames_and_dmcs_reward(name: str) -> None:
    spec = load_plugins(strict=False).env(name)
    env = gymnasium.make(f"lvspc_core.bridges.gym_register:lvspc/{name}-v{spec.version}", reward_mode="env-v1")  # DMC's own reward
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            warnings.filterwarnings("ignore", message=".*alternative render modes.*")
            check_env(env.unwrapped)
        obs, _ = env.reset(seed=0, options={"task": {"seed": 1}})
        assert obs.dtype == np.uint8 and obs.shape == spec.image_spec.shape
        assert env.spec.max_episode_steps == spec.max_steps
        _, reward, *_, info = env.step(np.array([0.5], dtype=np.float32))
        assert reward == -info["env_cost"] >= 0.0
    finally:
        env.close()

