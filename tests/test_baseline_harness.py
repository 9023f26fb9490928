"""The baseline harness with a tiny in-test agent: episodes, evaluations, --set, resume after a kill, the CLI,
and a sweep that mixes LVSPC variants with baselines (on the toys, small enough for seconds).

``baseline_registry`` is importable by name (``test_baseline_harness:baseline_registry``) so that spawned sweep
workers build the same registry as the test.
"""

from __future__ import annotations

import dataclasses
import json
from collections import Counter
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch

from _kill import KilledHere, kill_here
from _toy_run import TOY_RUN, read_lines
from lvspc_core.bridges.gym_export import LvspcEnv
from lvspc_core.config import ConfigError, config_to_dict
from lvspc_core.contracts.hookspecs import hookimpl
from lvspc_core.contracts.protocol import episode_seed, evaluation_seed
from lvspc_core.contracts.registry import LookupFailed, Provider, Registry, load_plugins
from lvspc_core.contracts.specs import BaselineContext, BaselineSpec, TaskCostSpec, TaskTerms
from lvspc_core.harness import faults
from lvspc_core.harness.baseline import (
    PRETRAIN_FILE,
    BaselineRunConfig,
    play_episode,
    resolve_baseline_config,
    run_baseline,
    with_recorded_reward_mode,
)
from lvspc_core.harness.results import RunDirectory
from lvspc_core.harness.runner import RunError
from lvspc_core.testing.toys import TOY_ENV, TOY_MODEL, ToyPlugin, ToyTrackCost, ToyTrackEnv, toy_env_spec

TINY = "tiny"
_PRESET = {"lr": 0.05, "batch": 8, "updates": 2, "action_repeat": 2, "noise": 0.5, "constant_action": None}
PRESETS = {"smoke": dict(_PRESET), "quick": dict(_PRESET), "paper": {**_PRESET, "batch": 32}}
#: (phase, episode) at which TinyAgent raises KeyboardInterrupt, as a kill would stop the process there.
CRASH: dict[str, Any] = {"at": None}


class Interrupted(KeyboardInterrupt):
    """A simulated kill mid-episode: raised after the episode's decisions, before the harness saves it."""


class TinyAgent:
    """A linear actor-critic on two image features (brightness-weighted column and row), with a replay
    buffer, Adam, its own numpy generator and torch's global one: enough state that a resume which forgot
    any of it would change the metrics."""

    def __init__(self, context: BaselineContext) -> None:
        hp = context.hyperparameters
        self.hp = dict(hp)
        self.action_repeat = int(hp["action_repeat"])
        self.low = torch.as_tensor(context.action_low)
        self.high = torch.as_tensor(context.action_high)
        k = len(context.action_low)
        torch.manual_seed(context.seed)
        self.actor = torch.nn.Linear(3, k)
        self.critic = torch.nn.Linear(3 + k, 1)
        self.optimiser = torch.optim.Adam([*self.actor.parameters(), *self.critic.parameters()], lr=float(hp["lr"]))
        self.rng = np.random.default_rng(context.seed)
        self.buffer = {"f": np.zeros((0, 3), np.float32), "a": np.zeros((0, k), np.float32), "r": np.zeros(0, np.float32)}
        self.episodes = 0
        self.features = np.zeros(3, np.float32)

    @staticmethod
    def _features(obs: np.ndarray) -> np.ndarray:
        img = obs.astype(np.float32).mean(axis=0) / 255.0
        weights = img / max(float(img.sum()), 1e-6)
        cols = np.linspace(-1, 1, img.shape[1])
        rows = np.linspace(-1, 1, img.shape[0])
        return np.array([(weights.sum(0) * cols).sum(), (weights.sum(1) * rows).sum(), 1.0], np.float32)

    def reset(self, observation: np.ndarray) -> None:
        self.features = self._features(observation)

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        if self.hp["constant_action"] is not None:
            return np.full(self.low.shape, float(self.hp["constant_action"]), np.float32)
        with torch.no_grad():
            a = torch.tanh(self.actor(torch.as_tensor(self._features(observation))))
        if explore:
            a = a + float(self.hp["noise"]) * torch.randn(a.shape) + 0.1 * torch.as_tensor(self.rng.normal(size=a.shape))
        return a.clamp(self.low, self.high).numpy().astype(np.float32)

    def observe(self, action: np.ndarray, reward: float, next_observation: np.ndarray, terminated: bool, truncated: bool) -> dict[str, float]:
        for key, value in (("f", self.features[None]), ("a", np.asarray(action, np.float32)[None]), ("r", np.float32([reward]))):
            self.buffer[key] = np.concatenate([self.buffer[key], value])
        self.features = self._features(next_observation)
        losses = []
        for _ in range(int(self.hp["updates"])):
            idx = self.rng.integers(0, len(self.buffer["r"]), size=int(self.hp["batch"]))
            f, a, r = (torch.as_tensor(self.buffer[k][idx]) for k in ("f", "a", "r"))
            critic = ((self.critic(torch.cat([f, a], -1))[:, 0] - r) ** 2).mean()
            actor = -self.critic(torch.cat([f, torch.tanh(self.actor(f))], -1)).mean()
            self.optimiser.zero_grad()
            (critic + 0.1 * actor).backward()
            self.optimiser.step()
            losses.append(float(critic.detach()))
        return {"critic": float(np.mean(losses)), "lr": self.optimiser.param_groups[0]["lr"]}

    def end_episode(self) -> dict[str, float]:
        self.episodes += 1
        if CRASH["at"] == self.episodes:
            raise Interrupted(f"simulated kill in the agent's episode {self.episodes}")
        return {"buffer": float(len(self.buffer["r"]))}

    def fine_tune(self, learning_rate: float) -> None:
        for group in self.optimiser.param_groups:
            group["lr"] = learning_rate

    def state_dict(self) -> dict[str, Any]:
        return {
            "actor": self.actor.state_dict(),  # an OrderedDict: the harness stores it as a dict
            "critic": self.critic.state_dict(),
            "optimiser": self.optimiser.state_dict(),
            "rng": self.rng.bit_generator.state,
            "buffer": dict(self.buffer),
            "episodes": self.episodes,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Keeps this agent's own learning rate, as lvspc-baselines' agents do: fine-tuning is the harness's."""
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        lr = self.optimiser.param_groups[0]["lr"]
        self.optimiser.load_state_dict(state["optimiser"])
        self.fine_tune(lr)
        self.rng.bit_generator.state = state["rng"]
        self.buffer = dict(state["buffer"])
        self.episodes = int(state["episodes"])


class DoubledToyCost(ToyTrackCost):
    """The toy cost twice over: a second cost of the toy pairing, to pre-train with by name."""

    def task_terms(self, z: torch.Tensor) -> TaskTerms:
        return TaskTerms(gated={"goal": 2 * (z[..., 0] - self.goal).abs()})


class TinyBaselinePlugin:
    @hookimpl
    def lvspc_register_baselines(self) -> list[BaselineSpec]:
        return [BaselineSpec(TINY, TinyAgent, PRESETS, "a linear actor-critic (test)")]

    @hookimpl
    def lvspc_register_costs(self) -> list[TaskCostSpec]:
        return [TaskCostSpec(env=TOY_ENV, model=TOY_MODEL, factory=DoubledToyCost, beta_max=1.0, name="toy_doubled", description="twice the toy cost (test)")]


def baseline_registry() -> Registry:
    """The toys and the tiny baseline, as two plugins (also the sweep's ``registry_factory``)."""
    return load_plugins(
        strict=True,
        entry_points=[],
        extra=[
            (ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy")),
            (TinyBaselinePlugin(), Provider("tiny", "lvspc-tiny", "0.1", "tiny")),
        ],
    )


@pytest.fixture
def registry() -> Registry:
    return baseline_registry()


@pytest.fixture(autouse=True)
def _no_crash() -> Any:
    CRASH["at"] = None
    yield
    CRASH["at"] = None


def _config(registry: Registry, **overrides: Any) -> BaselineRunConfig:
    pretrain_on = overrides.pop("pretrain_on", None)
    values = {"episodes": 4, "eval_every": 2, "eval_tasks": 2, "max_steps": 12, **overrides}
    return resolve_baseline_config(
        registry, algo=TINY, env=TOY_ENV, pretrain_on=pretrain_on, preset="smoke", seed=3, device="cpu", overrides=values
    )


# ----------------------------------------------------------------------------------------------- config


def test_config_takes_the_preset_then_set_values_and_names_allowed_keys(registry: Registry) -> None:
    config = _config(registry, lr=1, updates=3)
    assert config.hyperparameters["lr"] == 1.0 and type(config.hyperparameters["lr"]) is float
    assert (config.hyperparameters["updates"], config.hyperparameters["batch"]) == (3, 8)
    assert (config.model, config.variant, config.pretrain_episodes) == (TOY_MODEL, TINY, 0)
    assert BaselineRunConfig.model_validate(json.loads(config.model_dump_json())) == config
    with pytest.raises(ConfigError, match=r"unknown setting.*'batch', 'constant_action'.*'updates'"):
        _config(registry, learning_rate=0.1)
    with pytest.raises(ConfigError, match="expected a int"):
        _config(registry, updates=2.5)
    with pytest.raises(ConfigError, match="pretrain_episodes: set only with"):
        _config(registry, pretrain_episodes=3)
    with pytest.raises(ConfigError, match="finetune_lr: set only with"):
        _config(registry, finetune_lr=1e-3)
    assert config.finetune_lr is None
    pretrained = _config(registry, pretrain_on=TOY_MODEL, pretrain_episodes=2)
    assert (pretrained.variant, pretrained.pretrain_episodes, pretrained.finetune_lr) == ("tiny-pretrained", 2, 1e-4)
    with pytest.raises(LookupFailed, match="Installed baselines:\n  tiny"):
        resolve_baseline_config(registry, algo="curly", env=TOY_ENV)
    with pytest.raises(ConfigError, match=r"baseline 'tiny' has no such preset; choose one of \['paper', 'quick', 'smoke'\]"):
        resolve_baseline_config(registry, algo=TINY, env=TOY_ENV, preset="dmc")


def test_pretraining_takes_its_reward_from_the_chosen_cost_and_the_env_keeps_its_own(registry: Registry, tmp_path: Path) -> None:
    """--pretrain-cost NAME: the simple system's c (and so its reward) is that cost's; the complex env's is its own."""
    costs = {}
    for name in (None, "toy_doubled"):
        config = resolve_baseline_config(
            registry, algo=TINY, env=TOY_ENV, pretrain_on=TOY_MODEL, pretrain_cost=name, preset="smoke", seed=3, device="cpu",
            overrides={"episodes": 2, "eval_every": 2, "eval_tasks": 1, "max_steps": 12, "pretrain_episodes": 2, "constant_action": 0.3},
        )
        out = tmp_path / str(name)
        run_baseline(config, out, registry, progress=False)
        assert json.loads((out / "config.json").read_text())["pretrain_cost"] == name
        costs[name] = [[row["env_cost"] for row in read_lines(out / f)] for f in (PRETRAIN_FILE, "metrics.jsonl")]
    (pretrain, train), (pretrain_doubled, train_doubled) = costs[None], costs["toy_doubled"]
    assert min(pretrain) > 0 and pretrain_doubled == pytest.approx([2 * c for c in pretrain], rel=1e-12)
    assert train_doubled == train
    with pytest.raises(ConfigError, match="pretrain_cost = 'toy_doubled': a cost to pre-train with needs .*--pretrain-on MODEL"):
        resolve_baseline_config(registry, algo=TINY, env=TOY_ENV, pretrain_cost="toy_doubled", preset="smoke")
    with pytest.raises(LookupFailed, match=r"no cost named 'toy_track/toy_halved'.*its costs: toy_doubled, toy_integrator \(choose one with --pretrain-cost NAME\)"):
        resolve_baseline_config(registry, algo=TINY, env=TOY_ENV, pretrain_on=TOY_MODEL, pretrain_cost="toy_halved", preset="smoke")


def test_the_reward_mode_is_bounded_by_default_selectable_and_recorded(registry: Registry, tmp_path: Path) -> None:
    assert _config(registry).reward_mode == "bounded-v1"
    old = _config(registry, reward_mode="absorbing-v0")
    assert old.reward_mode == "absorbing-v0"
    with pytest.raises(ConfigError, match="reward_mode"):
        _config(registry, reward_mode="bounded-v9")
    for name, config in (("new", _config(registry, episodes=2)), ("old", _config(registry, episodes=2, reward_mode="absorbing-v0"))):
        summary = run_baseline(config, tmp_path / name, registry, progress=False)
        assert summary["reward_mode"] == config.reward_mode
        assert json.loads((tmp_path / name / "config.json").read_text())["reward_mode"] == config.reward_mode
    new, old_rows = (read_lines(tmp_path / n / "metrics.jsonl") for n in ("new", "old"))
    assert new[0]["losses"] != old_rows[0]["losses"]  # the agent learned from other rewards
    # a config.json from before the modes existed was made with absorbing-v0, and resumes with it
    stored = json.loads((tmp_path / "old" / "config.json").read_text())
    del stored["reward_mode"]
    (tmp_path / "old" / "config.json").write_text(json.dumps(stored))
    assert run_baseline(None, tmp_path / "old", registry, resume=True, progress=False)["reward_mode"] == "absorbing-v0"
    assert with_recorded_reward_mode(stored) == config_to_dict(old.model_copy(update={"episodes": 2}))


def test_the_torch_thread_count_is_recorded_and_kept_across_a_resume(registry: Registry, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    threads = torch.get_num_threads()
    run_baseline(_config(registry, episodes=1), tmp_path, registry, progress=False)
    assert json.loads((tmp_path / "plugins.json").read_text())["torch_threads"] == threads
    torch.set_num_threads(threads + 1)
    try:
        run_baseline(None, tmp_path, registry, resume=True, resume_overrides={"episodes": 2}, progress=True)
    finally:
        torch.set_num_threads(threads)
    assert json.loads((tmp_path / "plugins.json").read_text())["torch_threads"] == threads
    assert f"was made with {threads} torch threads and resumes with {threads + 1}: set OMP_NUM_THREADS={threads}" in capsys.readouterr().out


def _registry_with_warmup(steps_per_update: int) -> Registry:
    """The tiny baseline declaring a warm-up of ``updates × steps_per_update`` env steps."""

    class WarmingPlugin:
        @hookimpl
        def lvspc_register_baselines(self) -> list[BaselineSpec]:
            warmup = lambda hp, limit: int(hp["updates"]) * steps_per_update  # noqa: E731
            return [BaselineSpec(TINY, TinyAgent, PRESETS, "tiny with a warm-up (test)", warmup_steps=warmup)]

    return load_plugins(
        strict=True,
        entry_points=[],
        extra=[(ToyPlugin(), Provider("toy", "lvspc-toy", "0.0", "toy")), (WarmingPlugin(), Provider("w", "lvspc-w", "0.1", "w"))],
    )


def test_a_run_whose_warmup_exceeds_a_tenth_of_its_budget_is_refused(registry: Registry) -> None:
    # 4 episodes x 12 steps = 48 env steps: a warm-up of 2 updates x 2 steps (8 %) runs, x 3 steps (12 %) does not
    assert _config(_registry_with_warmup(2)).episodes == 4
    with pytest.raises(ConfigError, match=r"^  tiny warm-up: 6 env steps of random actions is 12% of this run's 4 episodes × 12 steps \(at most 10%\): run --episodes 5 or more"):
        _config(_registry_with_warmup(3))
    assert _config(_registry_with_warmup(3), episodes=5).episodes == 5
    assert _config(_registry_with_warmup(3), max_steps=30).episodes == 4  # the toy's own limit is 30: 4 x 30


# ----------------------------------------------------------------------------------------------- episodes


def test_an_evaluation_episode_replays_the_env_by_hand(registry: Registry) -> None:
    """Constant pushes, action repeat 2: the harness's outcome equals stepping ToyTrackEnv directly with
    the evaluation seed and task (steps, cost summed per env step, success when the goal is first reached)."""
    env = LvspcEnv(toy_env_spec())
    task = ToyTrackEnv().test_tasks()[0]  # goal 1.0, start -1.0: +1 pushes reach it at step 25 of 30
    context = BaselineContext((1, 16, 16), env.action_space.low, env.action_space.high, {**_PRESET, "constant_action": 1.0}, 0, torch.device("cpu"))
    outcome = play_episode(TinyAgent(context), env, evaluation_seed(0), task, learn=False)
    direct = ToyTrackEnv()
    direct.reset(seed=evaluation_seed(0), options={"task": task})
    cost, steps, bounded = 0.0, 0, 0.0
    while True:
        _, _, terminated, truncated, info = direct.step(np.array([1.0]))
        steps += 1
        cost += info["env_cost"]
        bounded -= info["env_cost"] / (1.0 + abs(info["env_cost"]))  # bounded-v1's step reward, by hand
        if info["goal_reached"] or terminated or truncated:
            break
    assert info["goal_reached"] and outcome.success and outcome.failure_reason is None
    assert (steps, outcome.steps, outcome.decisions) == (25, 25, 13)  # the goal ends the 13th repeat early
    assert outcome.env_cost == pytest.approx(cost, rel=1e-12)
    assert outcome.episode_return == pytest.approx(bounded, rel=1e-12)  # no failure: the sum of -c/(1+|c|)
    assert outcome.losses == {}  # evaluation: no observe(), no end_episode()

    pushed_away = play_episode(TinyAgent(context), env, evaluation_seed(0), {"goal": [-1.9], "start": [-1.0, 0.0]}, learn=False)
    assert (pushed_away.success, pushed_away.failure_reason, pushed_away.steps) == (False, "time limit", 30)


def test_run_directory_holds_every_episode_and_evaluation(registry: Registry, tmp_path: Path) -> None:
    summary = run_baseline(_config(registry, reward_mode="env-v1"), tmp_path, registry, progress=False)  # return = -Σc
    for name in ("config.json", "plugins.json", "metrics.jsonl", "evaluations.jsonl", "timings.jsonl", "summary.json", "success.png", "state.safetensors"):
        assert (tmp_path / name).exists(), name
    metrics = read_lines(tmp_path / "metrics.jsonl")
    assert [m["episode"] for m in metrics] == [1, 2, 3, 4]
    assert all(m["steps"] <= 12 and m["decisions"] == (m["steps"] + 1) // 2 for m in metrics)
    assert all(m["success"] == (m["failure_reason"] is None) for m in metrics)
    assert all(set(m["losses"]) == {"critic", "lr", "buffer"} for m in metrics)
    # the replay buffer holds one transition per decision, across episodes
    assert [m["losses"]["buffer"] for m in metrics] == list(np.cumsum([m["decisions"] for m in metrics]).astype(float))
    evaluations = read_lines(tmp_path / "evaluations.jsonl")
    assert [e["episode"] for e in evaluations] == [0, 2, 4] and all(len(e["tasks"]) == 2 for e in evaluations)
    assert summary["evaluations"] == [
        {k: e[k] for k in ("episode", "env_steps", "success_rate", "mean_return")} for e in evaluations
    ]
    # each evaluation says how many training env steps preceded it, and its tasks' mean return
    assert [e["env_steps"] for e in evaluations] == [0, metrics[0]["steps"] + metrics[1]["steps"], sum(m["steps"] for m in metrics)]
    assert all(e["mean_return"] == pytest.approx(np.mean([t["return"] for t in e["tasks"]])) for e in evaluations)
    assert all(m["return"] == pytest.approx(-m["env_cost"]) or m["failure_reason"] not in (None, "time limit") for m in metrics)
    assert summary["episodes"] == 4 and summary["env_steps"] == sum(m["steps"] for m in metrics)
    assert json.loads((tmp_path / "config.json").read_text())["algo"] == TINY
    assert json.loads((tmp_path / "plugins.json").read_text())["versions"]["lvspc-tiny"] == "0.1"
    # training episode k uses LVSPC's reset seed of episode k: the same start as the env gives it
    first = read_lines(tmp_path / "timings.jsonl")[0]
    assert first["episode"] == 1 and first["env_s"] > 0
    assert episode_seed(3, 1) == 3 * 100_003 + 1


def _files(root: Path, names: tuple[str, ...]) -> dict[str, str]:
    return {n: (root / n).read_text() for n in names}


@pytest.mark.parametrize("pretrain", [False, True], ids=["direct", "pretrained"])
def test_resume_after_a_kill_gives_the_uninterrupted_run(registry: Registry, tmp_path: Path, pretrain: bool) -> None:
    extra = {"pretrain_on": TOY_MODEL, "pretrain_episodes": 2} if pretrain else {}
    names = ("metrics.jsonl", "evaluations.jsonl") + ((PRETRAIN_FILE,) if pretrain else ())
    whole = tmp_path / "whole"
    run_baseline(_config(registry, **extra), whole, registry, progress=False)

    cut = tmp_path / "cut"
    kills = [2, 4] if pretrain else [3]  # agent episodes: pre-training ones count first
    for at in kills:
        CRASH["at"] = at
        with pytest.raises(Interrupted):
            run_baseline(_config(registry, **extra), cut, registry, resume=(cut / "config.json").exists(), progress=False)
    CRASH["at"] = None
    with pytest.raises(Exception, match="already holds a run; continue it with --resume"):
        run_baseline(_config(registry, **extra), cut, registry, progress=False)
    summary = run_baseline(_config(registry, **extra), cut, registry, resume=True, progress=False)
    assert _files(cut, names) == _files(whole, names)
    assert summary["episodes"] == 4 and summary["pretrain_episodes"] == (2 if pretrain else 0)
    # the learning rate per phase: the preset's while pre-training, the paper's 1e-4 after it, resumes included
    def rates(name: str) -> set[float]:  # each row holds the mean over its updates
        return {round(row["losses"]["lr"], 12) for row in read_lines(cut / name) if "lr" in row["losses"]}

    assert rates("metrics.jsonl") == ({1e-4} if pretrain else {_PRESET["lr"]})
    if pretrain:
        assert rates(PRETRAIN_FILE) == {_PRESET["lr"]}
    assert not list(cut.glob(".*.tmp"))


#: (write point, pass) with 2 pre-training and 4 agent episodes: pre-training episodes commit first.
BASELINE_KILLS = [("config", 1), ("pretrain", 2), ("metrics", 2), ("evaluations", 2), ("timings", 4), ("plot", 4), ("state", 3), ("state", 6), ("summary", 1)]


@pytest.mark.parametrize(("point", "n"), BASELINE_KILLS, ids=[f"{p}-{n}" for p, n in BASELINE_KILLS])
def test_a_baseline_killed_at_a_write_point_resumes_with_every_episode_once(
    registry: Registry, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, point: str, n: int
) -> None:
    extra = {"pretrain_on": TOY_MODEL, "pretrain_episodes": 2}
    names = ("metrics.jsonl", "evaluations.jsonl", PRETRAIN_FILE)
    whole = tmp_path / "whole"
    run_baseline(_config(registry, **extra), whole, registry, progress=False)

    cut = tmp_path / "cut"
    monkeypatch.setattr(faults, "act", kill_here)
    monkeypatch.setattr(faults, "_passes", Counter())
    monkeypatch.setenv(faults.ENV, f"kill:{point}:{n}")
    with pytest.raises(KilledHere):
        run_baseline(_config(registry, **extra), cut, registry, progress=False)
    monkeypatch.delenv(faults.ENV)
    done = RunDirectory(cut).completed_episodes()
    on_disk = [m["episode"] for m in read_lines(cut / "metrics.jsonl")] if (cut / "metrics.jsonl").exists() else []
    assert on_disk in (list(range(1, done + 1)), list(range(1, done + 2)))  # the state's episodes, at most one more

    summary = run_baseline(_config(registry, **extra), cut, registry, resume=True, progress=False)
    assert summary["episodes"] == 4 and summary["pretrain_episodes"] == 2
    assert [row["episode"] for row in read_lines(cut / "timings.jsonl")] == [1, 2, 3, 4]
    assert _files(cut, names) == _files(whole, names)


def _never_built(**_: Any) -> Any:
    raise AssertionError("a resumed run built the newer env version")


class NewerToyPlugin(ToyPlugin):
    """A later release of the toys: the env at version 1 (and, with ``keep_old``, still version 0)."""

    def __init__(self, keep_old: bool) -> None:
        self.keep_old = keep_old

    @hookimpl
    def lvspc_register_envs(self) -> list[Any]:
        newer = dataclasses.replace(toy_env_spec(), version=1, factory=_never_built)
        return [newer, toy_env_spec()] if self.keep_old else [newer]


def _registry_with_newer_env(keep_old: bool) -> Registry:
    return load_plugins(
        strict=True,
        entry_points=[],
        extra=[
            (NewerToyPlugin(keep_old), Provider("toy", "lvspc-toy", "1.0", "toy")),
            (TinyBaselinePlugin(), Provider("tiny", "lvspc-tiny", "0.1", "tiny")),
        ],
    )


def test_a_resume_keeps_the_env_version_the_run_was_made_on(registry: Registry, tmp_path: Path) -> None:
    """A bare --env means the latest version when a run starts; installing a newer one must not change the
    task of a run halfway, and where its version is gone the resume is refused in one line."""
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    run_baseline(_config(registry), whole, registry, progress=False)
    run_baseline(_config(registry, episodes=2), cut, registry, progress=False)
    assert json.loads((cut / "plugins.json").read_text())["env"] == f"{TOY_ENV}-v0"
    newer = _registry_with_newer_env(keep_old=True)
    assert newer.env(TOY_ENV).id == f"{TOY_ENV}-v1"
    run_baseline(None, cut, newer, resume=True, resume_overrides={"episodes": 4}, progress=False)
    names = ("metrics.jsonl", "evaluations.jsonl")
    assert _files(cut, names) == _files(whole, names)
    assert json.loads((cut / "plugins.json").read_text())["env"] == f"{TOY_ENV}-v0"
    with pytest.raises(RunError, match=rf"made on env {TOY_ENV}-v0, which no installed plugin provides \(installed: {TOY_ENV}-v1\)"):
        run_baseline(None, cut, _registry_with_newer_env(keep_old=False), resume=True, progress=False)


# ----------------------------------------------------------------------------------------------- CLI


def _cli(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    from lvspc_core import cli

    monkeypatch.setattr(cli, "_registry", lambda strict=False: baseline_registry())
    code = cli.main(["baseline", *argv])
    captured = capsys.readouterr()
    return code, captured.out, captured.err


def test_cli_names_the_installed_baselines_for_an_unknown_algo(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    code, _, err = _cli(monkeypatch, capsys, "--algo", "curl", "--env", TOY_ENV, "--out", str(tmp_path / "x"))
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "no baseline named 'curl' is installed" in err and "tiny" in err and "lvspc-tiny" in err
    code, _, err = _cli(monkeypatch, capsys, "--algo", TINY, "--env", TOY_ENV, "--set", "batchsize=4", "--out", str(tmp_path / "x"))
    assert code == 2 and "'batch'" in err and "eval_every" in err
    assert not (tmp_path / "x").exists()


def test_cli_runs_resumes_and_refuses_another_config(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = str(tmp_path / "run")
    common = ("--algo", TINY, "--env", TOY_ENV, "--preset", "smoke", "--seed", "1", "--device", "cpu", "--out", out, "--no-progress")
    code, stdout, _ = _cli(monkeypatch, capsys, *common, "--set", "max_steps=6", "--set", "eval_tasks=1", "--episodes", "1")
    assert code == 0 and f"run directory: {out}" in stdout
    assert [m["episode"] for m in read_lines(Path(out) / "metrics.jsonl")] == [1]
    code, _, err = _cli(monkeypatch, capsys, *common, "--set", "max_steps=7", "--set", "eval_tasks=1", "--resume")
    assert code == 2 and "max_steps: 6 (stored) vs 7 (given)" in err
    code, stdout, _ = _cli(monkeypatch, capsys, "--out", out, "--resume", "--no-progress")
    assert code == 0 and json.loads(stdout[: stdout.rindex("}") + 1])["episodes"] == 1
    # A resume names no option it would drop: --episodes extends the run, anything else is refused.
    code, _, err = _cli(monkeypatch, capsys, "--out", out, "--resume", "--seed", "2")
    assert code == 2 and "drop --seed" in err
    code, stdout, _ = _cli(monkeypatch, capsys, "--out", out, "--resume", "--episodes", "2", "--no-progress")
    assert code == 0 and [m["episode"] for m in read_lines(Path(out) / "metrics.jsonl")] == [1, 2]
    code, _, err = _cli(monkeypatch, capsys, "--out", out, "--resume", "--episodes", "1")
    assert code == 2 and "at least 2" in err


def test_cli_resumes_a_run_from_before_reward_modes_only_with_its_reward(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str], tmp_path: Path) -> None:
    out = str(tmp_path / "run")
    common = ("--algo", TINY, "--env", TOY_ENV, "--preset", "smoke", "--seed", "1", "--device", "cpu", "--out", out, "--no-progress", "--set", "eval_tasks=1")
    code, _, _ = _cli(monkeypatch, capsys, *common, "--episodes", "1", "--set", "reward_mode=absorbing-v0")
    config = Path(out) / "config.json"
    config.write_text(json.dumps({k: v for k, v in json.loads(config.read_text()).items() if k != "reward_mode"}))
    code, _, err = _cli(monkeypatch, capsys, *common, "--episodes", "2", "--resume")
    assert code == 2 and "reward_mode: 'absorbing-v0' (stored) vs 'bounded-v1' (given)" in err
    code, _, _ = _cli(monkeypatch, capsys, *common, "--episodes", "2", "--resume", "--set", "reward_mode=absorbing-v0")
    assert code == 0 and [m["episode"] for m in read_lines(Path(out) / "metrics.jsonl")] == [1, 2]


def test_a_sweep_continues_a_run_from_before_reward_modes_only_with_its_reward(registry: Registry, tmp_path: Path) -> None:
    from lvspc_core.harness.sweep import PlannedRun, SweepError, run_status

    old = _config(registry, episodes=1, reward_mode="absorbing-v0")
    run_baseline(old, tmp_path, registry, progress=False)
    config = tmp_path / "config.json"
    config.write_text(json.dumps({k: v for k, v in json.loads(config.read_text()).items() if k != "reward_mode"}))
    assert run_status(PlannedRun(TOY_MODEL, TOY_ENV, TINY, 3, old, tmp_path)) == "done"
    with pytest.raises(SweepError, match="reward_mode: 'absorbing-v0' \\(stored\\) vs 'bounded-v1' \\(sweep\\)"):
        run_status(PlannedRun(TOY_MODEL, TOY_ENV, TINY, 3, old.model_copy(update={"reward_mode": "bounded-v1"}), tmp_path))


# ----------------------------------------------------------------------------------------------- sweep + report


def test_a_sweep_mixes_lvspc_and_baselines_and_the_report_draws_them_on_a_log_axis(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import matplotlib.axes

    from _toy_run import toy_sweep_spec
    from lvspc_core.harness.report import report
    from lvspc_core.harness.sweep import make_spec, plan, run_sweep

    with pytest.raises(ConfigError, match=r"variants = \['curl'\]: neither LVSPC variants .* nor installed baselines \['tiny'\]"):
        make_spec(model=TOY_MODEL, env=TOY_ENV, variants=["full", "curl"], registry=baseline_registry())
    variants = ["no-gp", TINY, f"{TINY}-pretrained"]
    spec = toy_sweep_spec(tmp_path / "cache", variants=variants, seeds="0", registry=baseline_registry())
    out = tmp_path / "sweep"
    planned = {r.variant: r.config for r in plan(spec, out, baseline_registry())}
    assert planned[TINY].episodes == planned["no-gp"].episodes == 2  # [run] values the harness shares
    assert (planned[TINY].eval_tasks, planned[TINY].max_steps) == (1, TOY_RUN["max_steps"])
    assert (planned[f"{TINY}-pretrained"].pretrain_on, planned[f"{TINY}-pretrained"].pretrain_episodes) == (TOY_MODEL, 1)
    assert planned[f"{TINY}-pretrained"].pretrain_cost is None
    costed = spec.model_copy(update={"run": {**spec.run, "cost": "toy_doubled"}})  # LVSPC plans with it, so pre-training does
    planned_costed = {r.variant: r.config for r in plan(costed, out, baseline_registry())}
    assert (planned_costed[f"{TINY}-pretrained"].pretrain_cost, planned_costed[TINY].pretrain_cost) == ("toy_doubled", None)

    result = run_sweep(spec, out, registry_factory="test_baseline_harness:baseline_registry", log=lambda _: None)
    assert result.ok, [o.error for o in result.outcomes]
    for variant in variants:
        metrics = read_lines(out / variant / "seed-0" / "metrics.jsonl")
        assert [m["episode"] for m in metrics] == [1, 2]
    assert json.loads((out / TINY / "seed-0" / "config.json").read_text())["algo"] == TINY
    assert len(read_lines(out / f"{TINY}-pretrained" / "seed-0" / PRETRAIN_FILE)) == 1
    again = run_sweep(spec, out, registry_factory="test_baseline_harness:baseline_registry", log=lambda _: None)
    assert [o.status for o in again.outcomes] == ["skipped"] * 3

    scales: list[str] = []
    real = matplotlib.axes.Axes.set_xscale
    monkeypatch.setattr(matplotlib.axes.Axes, "set_xscale", lambda ax, value, **kw: (scales.append(value), real(ax, value, **kw)))
    files = report(out, video=False)
    text = files.markdown.read_text()
    assert f"| episodes | no-gp | {TINY} | {TINY}-pretrained |" in text
    assert "| first mean ≥ 0.90 |" in text and "| best mean |" in text
    assert scales == ["symlog"] and files.plot.exists()
    lvspc_only = report(out / "no-gp" / "seed-0", video=False)
    assert scales == ["symlog"] and lvspc_only.plot.exists()  # LVSPC alone keeps the linear axis
