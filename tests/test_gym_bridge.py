"""The Gymnasium bridge: Gymnasium's own env checker on every installed env and simple system, what the bridge
shows an agent (against the toy env stepped directly), the simple system against its hand-written dynamics,
and ``gymnasium.make`` in a fresh interpreter that never imports lvspc itself."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lvspc_core.bridges.gym_export import NAMESPACE, LvspcEnv, SimpleSystemEnv, env_id, simple_env_id, to_uint8
import lvspc_core.bridges.gym_register  # noqa: F401  (registers the installed envs, as gymnasium.make('MODULE:ID') does)
from lvspc_core.contracts.registry import Registry
from lvspc_core.testing.toys import (
    TOY_DT,
    TOY_ENV,
    TOY_IMAGE,
    TOY_MODEL,
    ToyDotRenderer,
    ToyTrackEnv,
    toy_env_spec,
    toy_sample_states,
)

INSTALLED = sorted(k for k in gymnasium.registry if k.startswith(f"{NAMESPACE}/"))


def _check(env: gymnasium.Env) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a checker warning is a failure, but for this one:
        # direct instances have no gymnasium spec, so the checker cannot try other render modes: nothing to try
        warnings.filterwarnings("ignore", message=".*alternative render modes.*")
        check_env(env)


def test_every_installed_env_and_its_simple_systems_are_registered() -> None:
    from lvspc_core.contracts.registry import load_plugins

    registry = load_plugins(strict=False)
    expected = {env_id(registry.env(n)) for n in registry.names("env")}
    expected |= {  # every version of an env has its simple systems (the tasks are the same)
        simple_env_id(c.spec.model, registry.env(n))
        for n in registry.names("env")
        for c in registry.components["cost"].values()
        if c.spec.env == registry.env(n).name
    }
    assert set(INSTALLED) == expected
    tether = registry.env("tether")
    assert {f"lvspc/tether-v{tether.version}", f"lvspc/simple-cartpole-tether-v{tether.version}"} <= set(INSTALLED)


@pytest.mark.parametrize("gym_id", INSTALLED)
def test_installed_env_passes_gymnasiums_checker(gym_id: str) -> None:
    env = gymnasium.make(gym_id)
    try:
        _check(env.unwrapped)
        obs, _ = env.reset(seed=0)
        assert obs.dtype == np.uint8 and obs.shape == env.observation_space.shape
    finally:
        env.close()


def test_toys_pass_gymnasiums_checker(toy_registry: Registry) -> None:
    _check(LvspcEnv(toy_env_spec()))
    _check(SimpleSystemEnv(toy_registry.pairing(TOY_MODEL, TOY_ENV)))


def test_bridge_shows_the_env_as_uint8_with_reward_minus_cost_and_the_limits() -> None:
    bridge = LvspcEnv(toy_env_spec(), max_steps=7, reward_mode="absorbing-v0")
    direct = ToyTrackEnv()
    task = direct.test_tasks()[1]
    obs, info = bridge.reset(seed=11, options={"task": task})
    ref, ref_info = direct.reset(seed=11, options={"task": task})
    assert info["task"] == ref_info["task"] == task
    assert obs.dtype == np.uint8 and obs.shape == TOY_IMAGE.shape
    np.testing.assert_array_equal(obs, np.round(ref * 255).astype(np.uint8))
    assert bridge.action_space.dtype == np.float32 and bridge.action_space.low.tolist() == [-1.0]
    for step in range(1, 8):
        obs, reward, terminated, truncated, info = bridge.step(np.array([0.3], np.float32))
        ref, _, _, _, ref_info = direct.step(np.array([np.float32(0.3)], dtype=np.float64))  # the Box's float32
        np.testing.assert_array_equal(obs, np.round(ref * 255).astype(np.uint8))
        assert reward == -ref_info["env_cost"] and not terminated
        assert truncated == (step == 7)  # the shortened limit, not the env's 30
    np.testing.assert_array_equal(info["true_state"], ref_info["true_state"])


def test_bridge_terminates_on_the_goal_and_on_failure() -> None:
    bridge = LvspcEnv(toy_env_spec(), reward_mode="absorbing-v0")
    bridge.reset(seed=0, options={"task": {"goal": [-0.95], "start": [-1.0, 0.0]}})
    _, _, terminated, truncated, info = bridge.step(np.array([0.0]))
    assert info["goal_reached"] and terminated and not truncated
    bridge.reset(seed=0, options={"task": {"goal": [0.0], "start": [1.9, 1.5]}})
    _, reward, terminated, truncated, info = bridge.step(np.array([1.0]))  # 0.15 m in one step: off screen
    assert terminated and not truncated and info["failure_reason"] == "off_screen"
    # an absorbing failure: the failing step's cost, and again for each of the 29 steps left of the toy's 30
    assert info["env_cost"] > 0 and reward == pytest.approx(-30 * info["env_cost"], rel=1e-12)
    short = LvspcEnv(toy_env_spec(), max_steps=7, reward_mode="absorbing-v0")  # the steps left count to the shortened limit
    short.reset(seed=0, options={"task": {"goal": [0.0], "start": [1.9, 1.5]}})
    short.step(np.array([0.0]))
    _, reward, terminated, _, info = short.step(np.array([1.0]))
    assert terminated and info["failed"] and reward == pytest.approx(-6 * info["env_cost"], rel=1e-12)


def test_unseeded_resets_follow_the_seeded_one() -> None:
    a, b = LvspcEnv(toy_env_spec()), LvspcEnv(toy_env_spec())
    a.reset(seed=5)
    b.reset(seed=5)
    for _ in range(3):
        np.testing.assert_array_equal(a.reset()[1]["true_state"], b.reset()[1]["true_state"])


def test_simple_system_steps_the_nominal_model_draws_one_appearance_and_prices_the_task(toy_registry: Registry) -> None:
    env = SimpleSystemEnv(toy_registry.pairing(TOY_MODEL, TOY_ENV), reward_mode="absorbing-v0")
    assert env.observation_space == LvspcEnv(toy_env_spec()).observation_space
    assert env.action_space == LvspcEnv(toy_env_spec()).action_space
    obs, info = env.reset(seed=21)
    assert info["task"] == ToyTrackEnv().reset(seed=21)[1]["task"]  # tasks drawn as the complex env draws them
    goal = info["task"]["goal"][0]
    rng = np.random.default_rng(21)
    z = toy_sample_states(rng, 1)[0]
    while abs(z[0] - goal) < 0.1:  # a start already at the goal is drawn again
        z = toy_sample_states(rng, 1)[0]
    appearance = ToyDotRenderer().sample_appearance(rng, 1)
    np.testing.assert_array_equal(info["true_state"], z)
    np.testing.assert_array_equal(obs, to_uint8(ToyDotRenderer().render(z[None], appearance)[0], TOY_IMAGE))
    mass, damping = 1.0, 0.1  # the toy model's nominal ρ
    for u in (0.7, -0.2, 1.0):
        obs, reward, terminated, _, info = env.step(np.array([u], np.float32))
        v = z[1] + TOY_DT * (np.float32(u) / mass - damping * z[1])
        z = np.array([z[0] + TOY_DT * v, v])
        np.testing.assert_allclose(info["true_state"], z, rtol=1e-12)
        assert reward == pytest.approx(-abs(z[0] - goal), rel=1e-12)
        assert terminated == (abs(z[0] - goal) < 0.1)
        np.testing.assert_array_equal(obs, to_uint8(ToyDotRenderer().render(z[None], appearance)[0], TOY_IMAGE))


def test_simple_system_ends_at_the_goal(toy_registry: Registry) -> None:
    env = SimpleSystemEnv(toy_registry.pairing(TOY_MODEL, TOY_ENV), reward_mode="absorbing-v0")
    seed = next(s for s in range(100) if abs(toy_sample_states(np.random.default_rng(s), 1)[0, 1]) > 1.2)
    x, v = toy_sample_states(np.random.default_rng(seed), 1)[0]
    x_next = x + TOY_DT * (v - TOY_DT * 0.1 * v)  # u = 0, nominal damping
    goal = float(x_next + 0.05 * np.sign(v))  # 0.05 past the next position: the start is >= 0.17 away
    env.reset(seed=seed, options={"task": {"goal": [goal], "start": [0.0, 0.0]}})
    _, reward, terminated, _, info = env.step(np.array([0.0]))
    assert terminated and info["goal_reached"] and reward == pytest.approx(-0.05, rel=1e-9)


def test_gymnasium_makes_an_lvspc_env_without_importing_lvspc() -> None:
    from lvspc_core.contracts.registry import load_plugins

    tether = env_id(load_plugins(strict=False).env("tether"))
    script = (
        "import sys, gymnasium\n"
        "assert not any(m.startswith('lvspc') for m in sys.modules)\n"
        f"env = gymnasium.make('lvspc_core.bridges.gym_register:{tether}')\n"
        "obs, info = env.reset(seed=0)\n"
        "print(env.spec.id, env.spec.max_episode_steps, obs.shape, obs.dtype, 'env_cost' in info)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == f"{tether} 100 (1, 64, 64) uint8 True"


def test_importing_the_bridge_discovers_no_plugins() -> None:
    """Lazy discovery: importing the export bridge (as the baseline harness does) loads no plugin and registers
    nothing with Gymnasium; only importing ``gym_register`` does."""
    script = (
        "import sys, gymnasium\n"
        "import lvspc_core.bridges.gym_export, lvspc_core.harness.baseline\n"
        "plugins = sorted(m for m in sys.modules if m.startswith('lvspc_') and not m.startswith('lvspc_core'))\n"
        "print(plugins, sorted(k for k in gymnasium.registry if k.startswith('lvspc/')))\n"
        "import lvspc_core.bridges.gym_register\n"
        "print('lvspc/tether-v2' in gymnasium.registry)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split("\n")[:2] == ["[] []", "True"]


def test_bad_bridge_arguments_are_one_clear_error(toy_registry: Registry) -> None:
    for bad in (-5, 0, 2.5):
        with pytest.raises(ValueError, match=r"max_steps must be an int >= 1 \(or None for the env's 30\), got"):
            LvspcEnv(toy_env_spec(), max_steps=bad)  # type: ignore[arg-type]
        with pytest.raises(ValueError, match="max_steps must be an int >= 1"):
            SimpleSystemEnv(toy_registry.pairing(TOY_MODEL, TOY_ENV), max_steps=bad)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match=r"reward_mode must be one of \['absorbing-v0', 'bounded-v1', 'env-v1'\], got 'v2'"):
        LvspcEnv(toy_env_spec(), reward_mode="v2")  # type: ignore[arg-type]
    for env in (LvspcEnv(toy_env_spec()), SimpleSystemEnv(toy_registry.pairing(TOY_MODEL, TOY_ENV))):
        with pytest.raises(ValueError, match=r"options\['task'\] must be a task dict such as .*test_tasks\(\)\[i\], got 999"):
            env.reset(seed=0, options={"task": 999})


def test_gymnasium_make_refuses_an_env_other_than_its_id_names() -> None:
    from lvspc_core.contracts.registry import load_plugins

    heavy = env_id(load_plugins(strict=False).env("tether_heavy"))
    tether = env_id(load_plugins(strict=False).env("tether"))
    with pytest.raises(ValueError, match=f"{tether} is not env 'tether_heavy' \\(that is {heavy}\\): make '{heavy}' instead"):
        gymnasium.make(tether, env="tether_heavy")
    with pytest.raises(ValueError, match="max_steps must be an int >= 1"):
        gymnasium.make(tether, max_steps=-5)
