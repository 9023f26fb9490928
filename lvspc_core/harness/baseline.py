"""``lvspc baseline``: an RL baseline (a :class:`~lvspc_core.contracts.specs.BaselineSpec` plugin) as Algorithm 1's learner.

The baseline is trained on the complex env through the Gymnasium bridge (:mod:`lvspc_core.bridges.gym_export`) by the loop
that trains LVSPC (:func:`lvspc_core.harness.loop.train`), under the same protocol (:mod:`lvspc_core.contracts.protocol`)
and recorder (:mod:`lvspc_core.harness.recorder`), so the two compare like for like:

* training episode k resets the env with the seed LVSPC's episode k uses, so both see the same tasks;
* every ``eval_every`` episodes (and before the first, and after the last) the agent acts without exploring
  on the env's fixed test tasks, reset with :func:`lvspc_core.contracts.protocol.evaluation_seed`, and learns nothing;
* an episode succeeds when the goal is first reached; a failure, the env's own end or the time limit fails
  it, with the same reasons (:func:`lvspc_core.contracts.protocol.outcome`);
* the run directory is the one ``lvspc run`` writes (:class:`~lvspc_core.harness.results.RunDirectory`): config.json
  (a :class:`BaselineRunConfig`), plugins.json, metrics.jsonl, evaluations.jsonl, timings.jsonl,
  summary.json with ``evaluations`` [{episode, env_steps, success_rate, mean_return}], success.png; plus pretrain.jsonl when the agent
  was first trained on the simple system (``--pretrain-on MODEL``: :class:`~lvspc_core.bridges.gym_export.SimpleSystemEnv`).

The reward is the run's ``reward_mode`` (:mod:`lvspc_core.bridges.rewards`, recorded in config.json and
summary.json). A run whose random warm-up (the agent's ``BaselineSpec.warmup_steps``) would take more than
:data:`WARMUP_SHARE` of its env-step budget (episodes × time limit) is refused before it starts: such a run
measures the warm-up, not the algorithm.

Each agent decision repeats its action ``agent.action_repeat`` env steps and passes the summed reward to
``agent.observe``. After every episode (pre-training ones too) the agent's ``state_dict()``, the count of
pre-training episodes and the global RNG states are committed after the records they cover
(:meth:`lvspc_core.harness.recorder.RunRecorder.commit`: atomic, never a pickle), so ``resume=True`` continues after
the last saved episode and every episode appears once; with the same seed on the same machine, a resumed
run's metrics equal an uninterrupted one's.
"""
from __future__ import annotations

import json
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any, Literal

import gymnasium
import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from tqdm.auto import tqdm

from lvspc_core.bridges.gym_export import LvspcEnv, SimpleSystemEnv
from lvspc_core.bridges.rewards import DEFAULT_REWARD_MODE, LEGACY_REWARD_MODE, RewardMode
from lvspc_core.config import ConfigError, Device, config_to_dict
from lvspc_core.contracts.protocol import EpisodeRecord, episode_seed, evaluation_seed, evaluation_tasks, outcome
from lvspc_core.contracts.registry import Registry
from lvspc_core.contracts.specs import BaselineAgent, BaselineContext, BaselineSpec, Pairing
from lvspc_core.devices import resolve_device
from lvspc_core.harness.faults import armed, write_point
from lvspc_core.harness.live_view import LiveView
from lvspc_core.harness.loop import train
from lvspc_core.harness.recorder import RunRecorder, seed_globals
from lvspc_core.harness.results import RunDirectory, RunError, atomic_write_json

PRETRAINED = "-pretrained"
#: Pre-training episode p resets the simple system with ``episode_seed(seed, p) + PRETRAIN_SEED_OFFSET``:
#: seeds no training episode of a run uses.
PRETRAIN_SEED_OFFSET = 50_000
PRETRAIN_STREAM = "pretrain"
PRETRAIN_FILE = f"{PRETRAIN_STREAM}.jsonl"
#: The run's timing totals (``timings["pretrain_s"]``, ...).
STAGES = ("pretrain", "train_env", "train_agent", "evaluation")

#: The harness's part of each preset (the agent's part is the BaselineSpec's presets). smoke matches
#: LVSPC's smoke preset; quick and paper run to the episode counts of the paper's Fig. 3b/3d.
HARNESS_PRESETS: dict[str, dict[str, Any]] = {
    name: {"reward_mode": DEFAULT_REWARD_MODE, **values}
    for name, values in {
        "smoke": {"episodes": 2, "eval_every": 2, "eval_tasks": 2, "max_steps": 25, "pretrain_episodes": 1, "finetune_lr": 1e-4},
        "quick": {"episodes": 100, "eval_every": 10, "eval_tasks": None, "max_steps": None, "pretrain_episodes": 50, "finetune_lr": 1e-4},
        "paper": {"episodes": 500, "eval_every": 10, "eval_tasks": None, "max_steps": None, "pretrain_episodes": 200, "finetune_lr": 1e-4},
        # DeepMind Control as CURL reports it: 100 episodes of 1,000 env steps = 100k env steps, an evaluation
        # on the env's 10 test tasks every 10k env steps, on DMC's own reward (env-v1). A baseline that provides
        # a "dmc" preset supports it.
        "dmc": {"episodes": 100, "eval_every": 10, "eval_tasks": None, "max_steps": None, "pretrain_episodes": 50, "finetune_lr": 1e-4, "reward_mode": "env-v1"},
    }.items()
}
#: The harness presets: every baseline's three (:data:`lvspc_core.contracts.specs.BASELINE_PRESETS`), and ``dmc``.
BaselinePresetName = Literal["paper", "quick", "smoke", "dmc"]
#: ``--set`` keys that configure the harness rather than the agent.
HARNESS_KEYS: tuple[str, ...] = ("episodes", "eval_every", "eval_tasks", "max_steps", "pretrain_episodes", "finetune_lr", "reward_mode", "tensorboard")
#: The most of a run's env-step budget (episodes × time limit) its random warm-up may take. CURL's own
#: warm-up, 1,000 decisions at action repeat 8, is 8 % of its 100k-step benchmark; PlaNet's 5 seed episodes
#: are 1 % of its 500.
WARMUP_SHARE = 0.1
#: Harness keys that mean something only for a pre-trained run.
PRETRAIN_KEYS: tuple[str, ...] = ("pretrain_episodes", "finetune_lr")
#: BaselineRunConfig fields a resumed run may change (they do not change what it computes).
BASELINE_RESUME_FREE_FIELDS = frozenset({"device", "tensorboard"})
#: ... and what it may raise: more episodes extend a run (each episode still exactly once).
BASELINE_RESUME_EXTENDS = frozenset({"episodes"})

Hyperparameter = bool | int | float | str | None


class BaselineRunConfig(BaseModel):
    """Everything one ``lvspc baseline`` run needs; stored resolved in its config.json.

    ``variant`` names the run in sweeps and reports: the algorithm, ``-pretrained`` when it was pre-trained
    on the simple system. ``model`` is the simple model paired with ``env`` (the one pre-trained on; None
    when the env has no single paired model and none was named).
    """

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    algo: str
    env: str
    model: str | None = None
    variant: str
    preset: BaselinePresetName = "quick"
    seed: int = Field(0, ge=0)
    episodes: int = Field(ge=1)
    eval_every: int = Field(ge=1, description="evaluate on the env's test tasks every N episodes")
    eval_tasks: int | None = Field(None, ge=1, description="first N test tasks per evaluation (None: all)")
    max_steps: int | None = Field(None, ge=1, description="episode time limit (None: the env's)")
    pretrain_on: str | None = Field(None, description="simple model trained on first (its dynamics + renderer)")
    pretrain_cost: str | None = Field(
        None, description="the simple system's task cost, whose -c is the pre-training reward (None: the model's own; `lvspc plugins` lists them)"
    )
    pretrain_episodes: int = Field(0, ge=0)
    finetune_lr: float | None = Field(None, gt=0, description="every optimiser's learning rate after pre-training (the paper: 1e-4)")
    device: Device = "auto"
    reward_mode: RewardMode = Field(
        LEGACY_REWARD_MODE,
        description="how c_env becomes the reward (lvspc_core.bridges.rewards); a config.json without it predates the modes",
    )
    tensorboard: bool = Field(True, description="TensorBoard scalars in OUT/tb/ when tensorboard is installed (lvspc_core/harness/live_view.py)")
    hyperparameters: dict[str, Hyperparameter]

    @model_validator(mode="after")
    def _consistent(self) -> BaselineRunConfig:
        if self.variant != baseline_variant(self.algo, self.pretrain_on is not None):
            raise ValueError(f"variant {self.variant!r} does not match algo {self.algo!r} and pretrain_on {self.pretrain_on!r}")
        if (self.pretrain_on is None) != (self.pretrain_episodes == 0):
            raise ValueError("pretrain_episodes must be >= 1 with pretrain_on, and 0 without it")
        if (self.pretrain_on is None) != (self.finetune_lr is None):
            raise ValueError("finetune_lr is set with pretrain_on, and None without it")
        if self.pretrain_on is None and self.pretrain_cost is not None:
            raise ValueError("pretrain_cost is set only with pretrain_on")
        if self.pretrain_on is not None and self.model != self.pretrain_on:
            raise ValueError(f"model {self.model!r} must be the pretrain_on model {self.pretrain_on!r}")
        return self


def baseline_variant(algo: str, pretrained: bool) -> str:
    """``curl`` or ``curl-pretrained``: a baseline's name in sweeps and reports."""
    return algo + (PRETRAINED if pretrained else "")


def split_variant(variant: str) -> tuple[str, bool]:
    """``"curl-pretrained"`` → ``("curl", True)``; ``"planet"`` → ``("planet", False)``."""
    if variant.endswith(PRETRAINED):
        return variant.removesuffix(PRETRAINED), True
    return variant, False


def is_baseline_config(config: Mapping[str, Any]) -> bool:
    """A stored or planned config dict of a baseline run (LVSPC's RunConfig has no ``algo``)."""
    return "algo" in config


def with_recorded_reward_mode(stored: Mapping[str, Any]) -> dict[str, Any]:
    """A stored baseline config.json with the reward mode it was made with, also where it predates the field
    (:data:`~lvspc_core.bridges.rewards.LEGACY_REWARD_MODE`), so it compares equal to the same run planned today."""
    return {"reward_mode": LEGACY_REWARD_MODE, **stored}


def check_warmup(spec: BaselineSpec, config: BaselineRunConfig, env_limit: int) -> None:
    """Refuse, in one line, a run whose random warm-up takes more than :data:`WARMUP_SHARE` of its budget."""
    if spec.warmup_steps is None:
        return
    limit = min(env_limit, config.max_steps or env_limit)
    warmup, budget = spec.warmup_steps(config.hyperparameters, limit), config.episodes * limit
    if warmup > WARMUP_SHARE * budget:
        needed = math.ceil(warmup / (WARMUP_SHARE * limit))
        raise ConfigError(
            f"  {config.algo} warm-up: {warmup} env steps of random actions is {warmup / budget:.0%} of this run's "
            f"{config.episodes} episodes × {limit} steps (at most {WARMUP_SHARE:.0%}): run --episodes {needed} or more, "
            "or shorten the warm-up with --set"
        )


def _paired_model(registry: Registry, env: str) -> str | None:
    models = sorted({c.spec.model for c in registry.components["cost"].values() if c.spec.env == env})
    return models[0] if len(models) == 1 else None


def _coerce(key: str, value: Any, default: Hyperparameter) -> Hyperparameter:
    """A ``--set`` value checked against the type of the preset's value (an int where a float goes is fine)."""
    if isinstance(default, float) and type(value) is int:
        return float(value)
    if default is None or type(value) is type(default):
        return value
    raise ConfigError(f"  {key} = {value!r}: expected a {type(default).__name__} like the preset's {default!r}")


def resolve_baseline_config(
    registry: Registry,
    *,
    algo: str,
    env: str,
    model: str | None = None,
    pretrain_on: str | None = None,
    pretrain_cost: str | None = None,
    preset: str = "quick",
    seed: int = 0,
    device: str = "auto",
    overrides: Mapping[str, Any] | None = None,
) -> BaselineRunConfig:
    """The preset's harness and agent values, then ``overrides`` (``--set``), validated.

    Unknown names (algo, env, model) raise :class:`~lvspc_core.contracts.registry.LookupFailed` listing what is
    installed; an unknown ``--set`` key or a bad value raises :class:`~lvspc_core.config.ConfigError`.
    """
    spec: BaselineSpec = registry.baseline(algo)
    env_limit = registry.env(env).max_steps
    if preset not in HARNESS_PRESETS:
        raise ConfigError(f"  preset = {preset!r}: unknown preset; choose one of {sorted(HARNESS_PRESETS)}")
    if preset not in spec.presets:
        raise ConfigError(f"  preset = {preset!r}: baseline {algo!r} has no such preset; choose one of {sorted(spec.presets)}")
    if pretrain_on is None and pretrain_cost is not None:
        raise ConfigError(f"  pretrain_cost = {pretrain_cost!r}: a cost to pre-train with needs a simple model to pre-train on (--pretrain-on MODEL)")
    if pretrain_on is not None:
        if model is not None and model != pretrain_on:
            raise ConfigError(f"  model = {model!r}: a pre-trained baseline's model is the one it pre-trains on ({pretrain_on!r})")
        registry.pairing(pretrain_on, env, pretrain_cost, "--pretrain-cost")
        model = pretrain_on
    elif model is not None:
        registry.model(model)
    else:
        model = _paired_model(registry, env)
    harness = dict(HARNESS_PRESETS[preset])
    hyperparameters: dict[str, Any] = dict(spec.presets[preset])
    clash = sorted(set(hyperparameters) & set(HARNESS_KEYS))
    if clash:
        raise ConfigError(f"  baseline {algo!r}: hyperparameters {clash} have the names of harness settings; rename them")
    overrides = dict(overrides or {})
    for key in PRETRAIN_KEYS:
        if pretrain_on is None and key in overrides:
            raise ConfigError(f"  {key}: set only with a simple model to pre-train on (--pretrain-on MODEL)")
    for key, value in overrides.items():
        if key in HARNESS_KEYS:
            harness[key] = value
        elif key in hyperparameters:
            hyperparameters[key] = _coerce(key, value, hyperparameters[key])
        else:
            raise ConfigError(
                f"  {key} = {value!r}: unknown setting of baseline {algo!r}; the harness takes {list(HARNESS_KEYS)} "
                f"and {algo!r} takes {sorted(hyperparameters)}"
            )
    if pretrain_on is None:
        harness["pretrain_episodes"], harness["finetune_lr"] = 0, None
    data = {
        "algo": algo,
        "env": env,
        "model": model,
        "variant": baseline_variant(algo, pretrain_on is not None),
        "preset": preset,
        "seed": seed,
        "device": device,
        "pretrain_on": pretrain_on,
        "pretrain_cost": pretrain_cost,
        "hyperparameters": hyperparameters,
        **harness,
    }
    try:
        config = BaselineRunConfig.model_validate(data)
    except ValidationError as exc:
        lines = [f"  {'.'.join(str(p) for p in e['loc']) or '(config)'} = {e.get('input')!r}: {e['msg']}" for e in exc.errors()]
        raise ConfigError("invalid baseline configuration:\n" + "\n".join(lines)) from None
    check_warmup(spec, config, env_limit)
    return config


# --------------------------------------------------------------------------------------------- episodes


@dataclass
class EpisodeOutcome:
    """One episode of an agent: the numbers for the metrics, and where its time went (for the timings)."""

    success: bool
    steps: int
    decisions: int
    env_cost: float
    episode_return: float
    events: dict[str, int]
    failure_reason: str | None
    losses: dict[str, float] = field(default_factory=dict)
    env_s: float = 0.0
    agent_s: float = 0.0


def _mean_losses(reports: list[Mapping[str, float]]) -> dict[str, float]:
    """Per loss name, the mean over the updates that reported it (sorted names: metrics stay byte-stable)."""
    sums: dict[str, list[float]] = {}
    for report in reports:
        for name, value in report.items():
            sums.setdefault(str(name), []).append(float(value))
    return {name: float(np.mean(values)) for name, values in sorted(sums.items())}


def play_episode(
    agent: BaselineAgent,
    env: gymnasium.Env,
    seed: int,
    task: Mapping[str, Any] | None,
    learn: bool,
) -> EpisodeOutcome:
    """One episode: explore and learn (training) or act greedily and learn nothing (evaluation)."""
    options = {"task": dict(task)} if task is not None else None
    tick = time.perf_counter()
    obs, info = env.reset(seed=seed, options=options)
    env_s, agent_s = time.perf_counter() - tick, 0.0
    tick = time.perf_counter()
    agent.reset(obs)
    agent_s += time.perf_counter() - tick
    events: dict[str, int] = {}
    reports: list[Mapping[str, float]] = []
    steps = decisions = 0
    env_cost = episode_return = 0.0
    failure: str | None = None
    success = terminated = truncated = False
    low, high = env.action_space.low, env.action_space.high
    while not (terminated or truncated):
        tick = time.perf_counter()
        action = np.asarray(agent.act(obs, explore=learn), dtype=np.float32)
        agent_s += time.perf_counter() - tick
        if action.shape != low.shape or not np.isfinite(action).all():
            failure = f"non-finite or mis-shaped action (agent) at step {steps + 1}: {action.tolist()}"
            break
        action = np.clip(action, low, high)
        decisions += 1
        reward = 0.0
        tick = time.perf_counter()
        for _ in range(agent.action_repeat):
            obs, r, terminated, truncated, info = env.step(action)
            steps += 1
            reward += float(r)
            env_cost += float(info["env_cost"])
            for name, happened in info["events"].items():
                events[name] = events.get(name, 0) + int(bool(happened))
            if terminated or truncated:
                break
        env_s += time.perf_counter() - tick
        episode_return += reward
        if learn:
            tick = time.perf_counter()
            reports.append(agent.observe(action, reward, obs, bool(terminated), bool(truncated)))
            agent_s += time.perf_counter() - tick
    if failure is None:  # the loop ended with the env's terminated/truncated, so there is an outcome
        success, failure = outcome(info, terminated, truncated) or (False, "time limit")
    if learn:
        tick = time.perf_counter()
        reports.append(agent.end_episode())
        agent_s += time.perf_counter() - tick
    return EpisodeOutcome(
        success, steps, decisions, env_cost, episode_return, events, failure, _mean_losses(reports), env_s, agent_s
    )


def evaluate_agent(agent: BaselineAgent, env: gymnasium.Env, tasks: list[dict[str, Any]]) -> dict[str, Any]:
    """Success rate on the fixed test tasks, as :func:`lvspc_core.algorithm.evaluate` reports it, and the mean
    episode return (the sum of the bridge's rewards: what RL papers report, and the only score of an env
    without a goal, such as a DeepMind Control task)."""
    outcomes = []
    for i, task in enumerate(tasks):
        result = play_episode(agent, env, evaluation_seed(i), task, learn=False)
        outcomes.append(
            {
                "task": i,
                "success": result.success,
                "steps": result.steps,
                "return": result.episode_return,
                "failure_reason": result.failure_reason,
                "events": result.events,
            }
        )
    rate = sum(o["success"] for o in outcomes) / max(1, len(outcomes))
    mean_return = float(np.mean([o["return"] for o in outcomes])) if outcomes else math.nan
    return {"success_rate": rate, "mean_return": mean_return, "tasks": outcomes}


def _row(result: EpisodeOutcome) -> dict[str, Any]:
    """An episode's metrics row, after its "episode"."""
    return {
        "success": result.success,
        "steps": result.steps,
        "decisions": result.decisions,
        "env_cost": result.env_cost,
        "return": result.episode_return,
        "events": result.events,
        "failure_reason": result.failure_reason,
        "losses": result.losses,
    }


def _plain(tree: Any) -> Any:
    """Mappings as plain dicts (a torch module's ``state_dict()`` is an OrderedDict, which save_tree refuses)."""
    if isinstance(tree, Mapping):
        return {k: _plain(v) for k, v in tree.items()}
    if type(tree) in (list, tuple):
        return type(tree)(_plain(v) for v in tree)
    return tree


def build_agent(spec: BaselineSpec, context: BaselineContext) -> BaselineAgent:
    """The agent of ``spec``; a ValueError of its factory (a setting that does not fit the env) is a RunError."""
    try:
        agent = spec.factory(context)
    except ValueError as exc:
        raise RunError(f"baseline {spec.name!r} on this env: {exc}") from None
    if not isinstance(agent, BaselineAgent):
        raise RunError(f"baseline {spec.name!r}: its factory returned a {type(agent).__name__}, not a BaselineAgent")
    repeat = getattr(agent, "action_repeat", None)
    if type(repeat) is not int or repeat < 1:
        raise RunError(f"baseline {spec.name!r}: action_repeat must be an int >= 1, got {repeat!r}")
    return agent


class BaselineLearner:
    """An RL baseline as Algorithm 1's learner (lvspc_core/harness/loop.py ``train``): the agent learns online,
    during its training episodes, so :meth:`learn` only reports what the episode did."""

    state_keys = ("agent", "pretrained")

    def __init__(self, agent: BaselineAgent, env: LvspcEnv, tasks: list[dict[str, Any]], seed: int) -> None:
        self.agent, self.env, self.tasks, self.seed = agent, env, tasks, seed
        self.pretrained = 0  # pre-training episodes done

    def episode(self, episode: int) -> EpisodeOutcome:
        return play_episode(self.agent, self.env, episode_seed(self.seed, episode), None, learn=True)

    def learn(self, episode: int, result: EpisodeOutcome) -> EpisodeRecord:
        return EpisodeRecord(
            _row(result),
            {"env_s": result.env_s, "agent_s": result.agent_s, "steps": result.steps},
            {"train_env_s": result.env_s, "train_agent_s": result.agent_s},
            f"episode {episode:4d}: {'success' if result.success else 'fail   '} in {result.steps:3d} steps ({result.failure_reason or 'goal'})",
        )

    def evaluate(self, after: int) -> dict[str, Any]:
        return evaluate_agent(self.agent, self.env, self.tasks)

    def state(self) -> dict[str, Any]:
        return {"agent": _plain(self.agent.state_dict()), "pretrained": self.pretrained}

    def load_state(self, state: Mapping[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.pretrained = int(state["pretrained"])


# --------------------------------------------------------------------------------------------- the run


def run_baseline(
    config: BaselineRunConfig | None,
    out: Path,
    registry: Registry,
    resume: bool = False,
    progress: bool = True,
    resume_overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Train and evaluate the baseline of ``config`` into the run directory ``out``; returns the summary.

    With ``resume`` the stored config is used and ``config`` may be None (``resume_overrides`` may change only
    :data:`BASELINE_RESUME_FREE_FIELDS`). The run directory's lock is held throughout, as ``lvspc run`` does.
    """
    armed()  # a malformed LVSPC_FAULT is refused before anything is written
    if config is None and not resume:
        raise RunError("a new baseline run needs its configuration")
    with RunDirectory(Path(out)).held_for_run(resume, "start one without --resume") as rundir:
        return _run(config, rundir, registry, resume, progress, dict(resume_overrides or {}))


def _run(
    config: BaselineRunConfig | None, rundir: RunDirectory, registry: Registry, resume: bool, progress: bool, overrides: dict[str, Any]
) -> dict[str, Any]:
    log = (lambda msg: tqdm.write(msg)) if progress else (lambda msg: None)
    if not set(overrides) <= BASELINE_RESUME_FREE_FIELDS | BASELINE_RESUME_EXTENDS:
        raise RunError(f"resume_overrides: a resumed baseline run may change {sorted(BASELINE_RESUME_FREE_FIELDS | BASELINE_RESUME_EXTENDS)} only")
    if resume:
        try:
            config = BaselineRunConfig.model_validate({**json.loads(rundir.config.read_text()), **overrides})
        except (ValidationError, json.JSONDecodeError) as exc:
            why = exc.errors()[0]["msg"] if isinstance(exc, ValidationError) else str(exc)
            raise RunError(f"{rundir.config} is not a baseline run's configuration ({why}); {rundir.rerun_hint}") from None
        done = rundir.completed_episodes()
        if config.episodes < done:
            raise RunError(f"--resume {rundir.root}: it has {done} episodes already; --episodes must be at least {done}")
    elif rundir.exists() and (rundir.metrics.exists() or rundir.state.exists()):
        raise RunError(f"{rundir.root} already holds a run; continue it with --resume or choose another --out")
    assert config is not None
    spec = registry.baseline(config.algo)
    env_spec = registry.env(rundir.env_id(config.env, registry, resume))
    device = resolve_device(config.device)
    seed_globals(config.seed)
    rundir.root.mkdir(parents=True, exist_ok=True)
    atomic_write_json(rundir.config, config_to_dict(config))
    providers = {"baseline": registry.get("baseline", config.algo).provider.describe(), "env": registry.get("env", env_spec.id).provider.describe()}
    threads = _torch_threads(rundir, resume, log)
    atomic_write_json(
        rundir.plugins, {"env": env_spec.id, "providers": providers, "versions": registry.versions(), "torch_threads": threads}
    )
    write_point("config")

    env = LvspcEnv(env_spec, max_steps=config.max_steps, reward_mode=config.reward_mode)
    context = BaselineContext(
        observation_shape=env.observation_space.shape,  # type: ignore[arg-type]
        action_low=env.action_space.low.copy(),
        action_high=env.action_space.high.copy(),
        hyperparameters=MappingProxyType(dict(config.hyperparameters)),
        seed=config.seed,
        device=device,
    )
    agent = build_agent(spec, context)
    learner = BaselineLearner(agent, env, evaluation_tasks(env.env.test_tasks(), config.eval_tasks), config.seed)
    streams = (PRETRAIN_STREAM,) if config.pretrain_on is not None else ()
    live = LiveView(rundir.root, config.tensorboard)
    recorder = RunRecorder(rundir, f"{config.variant} on {config.env} seed {config.seed}", STAGES, log, streams, live)
    first = recorder.resume(learner.load_state, learner.state_keys) if resume else 1
    try:
        if config.pretrain_on is not None and learner.pretrained < config.pretrain_episodes:
            _pretrain(learner, recorder, config, registry.pairing(config.pretrain_on, env_spec.id, config.pretrain_cost), first - 1)
        if config.finetune_lr is not None:
            agent.fine_tune(config.finetune_lr)
        train(learner, recorder, first, config.episodes, config.eval_every, f"{config.variant}/{config.env}", progress)
    finally:
        env.close()
    return _write_summary(recorder, config)


def _pretrain(learner: BaselineLearner, recorder: RunRecorder, config: BaselineRunConfig, pairing: Pairing, episode: int) -> None:
    """The agent's episodes on the simple system, each committed as the training episodes are."""
    simple = SimpleSystemEnv(pairing, max_steps=config.max_steps, reward_mode=config.reward_mode)
    try:
        for p in range(learner.pretrained + 1, config.pretrain_episodes + 1):
            result = play_episode(learner.agent, simple, episode_seed(config.seed, p) + PRETRAIN_SEED_OFFSET, None, learn=True)
            message = f"pre-training episode {p:3d} on {config.pretrain_on}: {'success' if result.success else 'fail   '} in {result.steps} steps"
            recorder.record_row(PRETRAIN_STREAM, {"episode": p, **_row(result)}, {"pretrain_s": result.env_s + result.agent_s}, message)
            learner.pretrained = p
            recorder.commit(episode, learner.state())
    finally:
        simple.close()


def _torch_threads(rundir: RunDirectory, resume: bool, log: Any) -> int:
    """The torch thread count the run was made with (kept across resumes); a resume with another count is
    told that its values will leave the uninterrupted run's (another count sums in another order)."""
    import torch

    now = torch.get_num_threads()
    made = json.loads(rundir.plugins.read_text()).get("torch_threads") if resume and rundir.plugins.exists() else None
    if made is not None and made != now:
        log(
            f"warning: {rundir.root} was made with {made} torch threads and resumes with {now}: "
            f"set OMP_NUM_THREADS={made} to continue it exactly"
        )
    return int(made or now)


def _write_summary(recorder: RunRecorder, config: BaselineRunConfig) -> dict[str, Any]:
    metrics, pretrain = recorder.metrics, recorder.extra.get(PRETRAIN_STREAM, [])
    return recorder.write_summary(
        {
            "algo": config.algo,
            "model": config.model,
            "env": config.env,
            "variant": config.variant,
            "seed": config.seed,
            "reward_mode": config.reward_mode,
            "episodes": len(metrics),
            "evaluations": recorder.evaluation_scores(),
            "training_success_rate": recorder.training_success_rate(),
            "env_steps": recorder.env_steps(),
            "pretrain_on": config.pretrain_on,
            "pretrain_episodes": len(pretrain),
            "pretrain_success_rate": (sum(m["success"] for m in pretrain) / len(pretrain)) if pretrain else None,
            "timings": dict(recorder.timings),
        }
    )
