"""Speed of each installed baseline in the harness: env steps per second, acting and gradient updates per second.

    ./dev python -m benchmarks.bench_baselines [--env tether] [--algos curl planet] [--presets quick] \
        [--episodes 2] [--threads 2] [--device cpu] [--write]

Per (baseline, preset) the agent trains through :func:`lvspc_core.harness.baseline.play_episode` exactly as
``lvspc baseline`` does. Warm-up episodes (random actions until the agent's first gradient update: CURL's
``init_steps``, PlaNet's ``seed_episodes``) are not timed; then ``--episodes`` training episodes are, with the
agent's ``act`` and its learning (``observe`` + ``end_episode``) timed apart from the env's steps.

Reported: env steps per second of the env alone (through the Gymnasium bridge), milliseconds per exploring
decision (PlaNet: one CEM plan), gradient updates per second (the agent's own ``updates`` attribute, the
lvspc-baselines agents' convention; "—" for an agent without it) and per training episode, and training
episodes per hour. Early episodes end at a failure well before the time limit, so the decisions per timed
episode are printed beside the time limit's: an episode of a policy that survives costs more (CURL updates
once per decision; PlaNet updates a fixed number of times per episode and plans every decision). The last
column adds, per training episode, a greedy evaluation of the env's test tasks every ``eval_every``
episodes of the harness preset of the same name, each costed as a training episode's env and acting time.
"""

from __future__ import annotations

import argparse
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from benchmarks._report import parse_args, publish
from lvspc_core.bridges.gym_export import LvspcEnv
from lvspc_core.contracts.protocol import episode_seed
from lvspc_core.contracts.registry import load_plugins
from lvspc_core.contracts.specs import BaselineAgent, BaselineContext
from lvspc_core.devices import resolve_device
from lvspc_core.harness.baseline import HARNESS_PRESETS, build_agent, play_episode, resolve_baseline_config

#: Warm-up episodes before giving up on seeing a gradient update.
MAX_WARMUP_EPISODES = 400


class TimedAgent:
    """Delegates to an agent, adding up the wall time of its acting and of its learning."""

    def __init__(self, agent: BaselineAgent) -> None:
        self.agent = agent
        self.action_repeat = agent.action_repeat
        self.act_s = self.learn_s = 0.0

    def reset(self, observation: np.ndarray) -> None:
        self.agent.reset(observation)

    def act(self, observation: np.ndarray, explore: bool) -> np.ndarray:
        tick = time.perf_counter()
        try:
            return self.agent.act(observation, explore)
        finally:
            self.act_s += time.perf_counter() - tick

    def observe(self, *args: Any) -> dict[str, float]:
        tick = time.perf_counter()
        try:
            return self.agent.observe(*args)
        finally:
            self.learn_s += time.perf_counter() - tick

    def end_episode(self) -> dict[str, float]:
        tick = time.perf_counter()
        try:
            return self.agent.end_episode()
        finally:
            self.learn_s += time.perf_counter() - tick

    def fine_tune(self, learning_rate: float) -> None:
        self.agent.fine_tune(learning_rate)

    def state_dict(self) -> dict[str, Any]:
        return self.agent.state_dict()

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.agent.load_state_dict(state)


def updates(agent: TimedAgent) -> int | None:
    """The agent's count of gradient updates so far, where it keeps one (``updates``, as lvspc-baselines' do)."""
    count = getattr(agent.agent, "updates", None)
    return int(count) if isinstance(count, int) else None


@dataclass
class Row:
    algo: str
    preset: str
    env_steps_per_s: float
    act_ms: float
    updates_per_s: float | None
    updates_per_episode: float | None
    decisions_per_episode: float
    decisions_at_limit: int
    episode_s: float
    episodes_per_hour: float
    warmup: int


def env_rate(env: LvspcEnv, steps: int, seed: int) -> float:
    """Env steps per second with uniform random actions (resets not counted)."""
    rng = np.random.default_rng(seed)
    env.reset(seed=seed)
    elapsed = 0.0
    for _ in range(steps):
        action = rng.uniform(env.action_space.low, env.action_space.high).astype(np.float32)
        tick = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        elapsed += time.perf_counter() - tick
        if terminated or truncated:
            env.reset(seed=int(rng.integers(2**31)))
    return steps / elapsed


def measure(registry: Any, env: LvspcEnv, env_name: str, algo: str, preset: str, episodes: int, device: str, seed: int) -> Row:
    config = resolve_baseline_config(registry, algo=algo, env=env_name, preset=preset, seed=seed, device=device)
    context = BaselineContext(
        env.observation_space.shape, env.action_space.low.copy(), env.action_space.high.copy(),  # type: ignore[arg-type]
        dict(config.hyperparameters), seed, resolve_device(device),
    )
    agent = TimedAgent(build_agent(registry.baseline(algo), context))
    warmup = 0
    while (updates(agent) or 0) == 0:
        if warmup == MAX_WARMUP_EPISODES:
            raise RuntimeError(f"{algo} {preset}: no gradient update after {warmup} episodes")
        warmup += 1
        play_episode(agent, env, episode_seed(seed, warmup), None, learn=True)
    before = updates(agent)
    agent.act_s = agent.learn_s = 0.0
    env_s, steps, decisions = 0.0, 0, 0
    for k in range(episodes):
        result = play_episode(agent, env, episode_seed(seed, warmup + 1 + k), None, learn=True)
        env_s, steps, decisions = env_s + result.env_s, steps + result.steps, decisions + result.decisions
    after = updates(agent)
    done = None if before is None or after is None else after - before
    train_s = env_s + agent.act_s + agent.learn_s
    evaluation = len(env.env.test_tasks()) / HARNESS_PRESETS[preset]["eval_every"] * (env_s + agent.act_s) / episodes
    return Row(
        algo=algo,
        preset=preset,
        env_steps_per_s=steps / env_s,
        act_ms=1000 * agent.act_s / decisions,
        updates_per_s=done / agent.learn_s if done else None,
        updates_per_episode=done / episodes if done is not None else None,
        decisions_per_episode=decisions / episodes,
        decisions_at_limit=-(-env.max_steps // agent.action_repeat),
        episode_s=train_s / episodes,
        episodes_per_hour=3600 / (train_s / episodes + evaluation),
        warmup=warmup,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="tether")
    parser.add_argument("--algos", nargs="+", help="baselines to time (default: every installed one)")
    parser.add_argument("--presets", nargs="+", default=["quick"], choices=sorted(HARNESS_PRESETS))
    parser.add_argument("--episodes", type=int, default=2, help="timed training episodes per baseline and preset")
    parser.add_argument("--env-steps", type=int, default=300, help="random-action steps timing the env alone")
    parser.add_argument("--device", default="cpu", choices=("cpu", "cuda", "auto"))
    args = parse_args(parser, threads=2)
    registry = load_plugins()
    algos = args.algos or registry.names("baseline")
    env = LvspcEnv(registry.env(args.env))
    load_before = os.getloadavg()[0]
    alone = env_rate(env, args.env_steps, args.seed)
    rows = [measure(registry, env, args.env, a, p, args.episodes, args.device, args.seed) for a in algos for p in args.presets]
    env.close()

    def number(value: float | None, fmt: str) -> str:
        return "—" if value is None else format(value, fmt)

    lines = [
        f"On `{args.env}` ({args.device}, {torch.get_num_threads()} threads): the env alone runs "
        f"{alone:,.0f} steps/s with random actions. Per baseline, {args.episodes} timed training episodes after "
        "the warm-up (random actions until the first gradient update):",
        "",
        "| baseline | preset | env steps/s in training | ms per decision (act) | gradient updates/s | updates per episode | decisions per episode (timed / time limit) | s per training episode | training episodes/hour (with evaluations) | warm-up episodes |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    lines += [
        f"| {r.algo} | {r.preset} | {r.env_steps_per_s:,.0f} | {r.act_ms:.1f} | {number(r.updates_per_s, '.2f')} | "
        f"{number(r.updates_per_episode, '.0f')} | {r.decisions_per_episode:.0f} / {r.decisions_at_limit} | {r.episode_s:.1f} | {r.episodes_per_hour:,.0f} | {r.warmup} |"
        for r in rows
    ]
    publish("Baselines (CURL, PlaNet)", lines, "performance.md", load_before, args.write)


if __name__ == "__main__":
    main()
