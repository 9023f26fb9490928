"""The installed plugin registers both baselines and the random floor, and their ``paper`` presets are the papers'
values, and no preset's warm-up takes more than a tenth of its run."""

from __future__ import annotations

import math

import pytest

from lvspc_core.config import ConfigError
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.harness.baseline import HARNESS_PRESETS, resolve_baseline_config

from baselines_toys import context
from lvspc_baselines import curl, planet, random_policy


@pytest.fixture(scope="module")
def registry():
    return load_plugins(strict=False)


def test_both_baselines_are_registered_with_their_agents(registry) -> None:
    assert registry.baseline("curl").factory is curl.CurlAgent
    assert registry.baseline("planet").factory is planet.PlanetAgent
    assert registry.baseline("random").factory is random_policy.RandomAgent
    assert registry.get("baseline", "curl").provider.distribution == "lvspc-baselines"


def test_curl_paper_preset_is_curls_dmc_table() -> None:
    paper = curl.PRESETS["paper"]
    expected = {
        "batch_size": 512, "critic_lr": 1e-3, "actor_lr": 1e-3, "encoder_lr": 1e-3, "critic_tau": 0.01,
        "encoder_tau": 0.05, "actor_update_every": 2, "critic_target_update_every": 2, "init_temperature": 0.1,
        "replay_capacity": 100_000, "latent_dim": 50, "discount": 0.99, "init_steps": 1000, "frame_stack": 3,
        "hidden_dim": 1024, "action_repeat": 8, "alpha_lr": 1e-4,
    }  # fmt: skip
    assert {k: paper[k] for k in expected} == expected


def test_planet_paper_preset_is_planets_values() -> None:
    paper = planet.PRESETS["paper"]
    expected = {
        "deter_dim": 200, "stoch_dim": 30, "min_std": 0.1, "free_nats": 3.0, "bit_depth": 5, "seed_episodes": 5,
        "collect_interval": 100, "batch_size": 50, "chunk_length": 50, "lr": 1e-3, "adam_eps": 1e-4,
        "exploration_noise": 0.3, "horizon": 12, "candidates": 1000, "iterations": 10, "top_k": 100,
        "action_repeat": 8,
    }  # fmt: skip
    assert {k: paper[k] for k in expected} == expected


def test_curl_dmc_preset_is_the_released_codes_cartpole_run() -> None:
    """The values of CURL's released ``scripts/run.sh`` (cartpole swingup) and, where it sets none, ``train.py``'s
    defaults; 100x100 renders cropped to 84x84 (``--pre_transform_image_size 100 --image_size 84``)."""
    dmc = curl.PRESETS["dmc"]
    expected = {
        "action_repeat": 8, "frame_stack": 3, "crop_size": 84, "encoder": "curl", "batch_size": 128,
        "critic_lr": 1e-3, "actor_lr": 1e-3, "encoder_lr": 1e-3, "alpha_lr": 1e-4, "critic_beta": 0.9,
        "actor_beta": 0.9, "alpha_beta": 0.5, "critic_tau": 0.01, "encoder_tau": 0.05, "actor_update_every": 2,
        "critic_target_update_every": 2, "init_temperature": 0.1, "replay_capacity": 100_000, "latent_dim": 50,
        "hidden_dim": 1024, "discount": 0.99, "init_steps": 1000, "actor_log_std_min": -10.0, "actor_log_std_max": 2.0,
    }  # fmt: skip
    assert {k: dmc[k] for k in expected} == expected
    assert random_policy.PRESETS["dmc"]["action_repeat"] == dmc["action_repeat"]


@pytest.mark.parametrize(
    ("presets", "names"),
    [(curl.PRESETS, {"dmc"}), (planet.PRESETS, set()), (random_policy.PRESETS, {"dmc"})],
    ids=["curl", "planet", "random"],
)
def test_presets_share_their_keys_and_hold_json_scalars(presets, names) -> None:
    assert set(presets) == {"smoke", "quick", "paper"} | names
    keys = {frozenset(p) for p in presets.values()}
    assert len(keys) == 1
    assert all(isinstance(v, bool | int | float | str) for p in presets.values() for v in p.values())



@pytest.mark.parametrize("module", [curl, planet], ids=["curl", "planet"])
def test_fine_tune_sets_every_optimiser_and_a_reload_keeps_the_agents_rates(module) -> None:
    agent = (module.CurlAgent if module is curl else module.PlanetAgent)(context(module.PRESETS["smoke"]))
    rates = {lr for o in agent._optimisers().values() for lr in (g["lr"] for g in o.param_groups)}
    assert rates and max(rates) == 1e-3  # the presets' own, above the fine-tuning rate
    state = agent.state_dict()
    agent.fine_tune(1e-4)
    assert all(g["lr"] == 1e-4 for o in agent._optimisers().values() for g in o.param_groups)
    agent.load_state_dict(state)  # a checkpoint's rates do not override the agent's: fine-tuning stays the harness's
    assert all(g["lr"] == 1e-4 for o in agent._optimisers().values() for g in o.param_groups)


@pytest.mark.parametrize("algo", ["curl", "planet"])
@pytest.mark.parametrize("preset", ["smoke", "quick", "paper"])
def test_no_preset_spends_more_than_a_tenth_of_its_budget_on_the_warmup(registry, algo: str, preset: str) -> None:
    """Every installed env at the preset's episode count: the random warm-up is at most 10 % of the env steps
    (episodes × time limit); CURL ``paper`` keeps CURL's 1,000 decisions and is refused below 800 episodes
    of 100 steps (not on DeepMind Control's 1,000-step episodes), in one line naming the episodes it needs."""
    spec = registry.baseline(algo)
    for env in registry.names("env"):
        limit = min(registry.env(env).max_steps, HARNESS_PRESETS[preset]["max_steps"] or 10**9)
        warmup = spec.warmup_steps(spec.presets[preset], limit)
        episodes = math.ceil(warmup / (0.1 * limit))
        if algo == "curl" and preset == "paper" and episodes > HARNESS_PRESETS[preset]["episodes"]:
            with pytest.raises(ConfigError, match=rf"^  curl warm-up: 8000 env steps .* run --episodes {episodes} or more"):
                resolve_baseline_config(registry, algo=algo, env=env, preset=preset)
            resolve_baseline_config(registry, algo=algo, env=env, preset=preset, overrides={"episodes": episodes})
            continue
        config = resolve_baseline_config(registry, algo=algo, env=env, preset=preset)
        assert warmup <= 0.1 * config.episodes * limit, (env, warmup)
