"""PlaNet: CEM against an analytic optimum, the planner against random actions with a true model, the
RSSM's ELBO on a toy sequence, PlaNet's frame preprocessing, exact resumption, a smoke run, and PlaNet learning
end to end from pixels (planning well above random; open-loop frames better than copying the last one)."""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from baselines_toys import STEP, DotEnv, DotReturns, context, draw, drive, one_thread  # noqa: F401

from lvspc_core.contracts.safe_io import load_tree, save_tree
from lvspc_core.contracts.specs import BaselineAgent

from lvspc_baselines.cem import CemSettings, cem, plan
from lvspc_baselines.planet import PRESETS, PlanetAgent
from lvspc_baselines.rssm import WorldModel, preprocess

pytestmark = pytest.mark.usefixtures("one_thread")


def test_cem_finds_the_argmin_of_a_box_constrained_quadratic() -> None:
    gen = torch.Generator().manual_seed(0)
    centre = torch.tensor([[0.3, -0.7], [1.6, 0.0], [-0.2, -2.0]])  # two entries outside [-1, 1]
    weights = torch.tensor([[1.0, 3.0], [0.5, 2.0], [4.0, 1.0]])
    objective = lambda a: -(weights * (a - centre) ** 2).sum(dim=(1, 2))  # noqa: E731
    settings = CemSettings(horizon=3, candidates=500, iterations=12, top_k=50)
    best = cem(objective, action_dim=2, settings=settings, generator=gen)
    # a separable quadratic's minimiser over the box is the clipped unconstrained one
    torch.testing.assert_close(best, centre.clamp(-1.0, 1.0), rtol=0, atol=0.03)


def _random_returns(env: DotEnv, episodes: int) -> list[float]:
    """Returns of uniform random actions on ``env`` (seeded)."""
    rng = np.random.default_rng(0)
    returns = []
    for _ in range(episodes):
        env.reset()
        total, done = 0.0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 1))
            total += reward
            done = terminated or truncated
        returns.append(total)
    return returns


def test_planner_with_the_true_model_beats_random_actions() -> None:
    env = DotEnv(start=-0.8, goal=0.6, max_steps=15)
    gen = torch.Generator().manual_seed(1)
    obs, _ = env.reset()
    planned, done = 0.0, False
    while not done:
        action = plan(DotReturns(env.goal), torch.tensor([env.x]), 1, CemSettings(5, 100, 4, 10), gen)
        obs, reward, terminated, truncated, _ = env.step(action.numpy())
        planned += reward
        done = terminated or truncated
    random_returns = _random_returns(env, 20)
    # full speed to the goal, 1.4 away at 0.25 per step: rewards -1.15, -0.9, ..., -0.15 then the goal's -0.0
    optimal = -sum(1.4 - STEP * k for k in range(1, 6)) - 0.0
    assert planned >= optimal - 0.1
    assert planned > max(random_returns)


def test_preprocessing_quantises_to_five_bits_centres_and_dequantises() -> None:
    frames = torch.arange(256, dtype=torch.uint8).view(1, 1, 16, 16)
    out = preprocess(frames, 5, torch.Generator().manual_seed(0))
    low = (frames.to(torch.int64) >> 3).float() / 32 - 0.5
    assert torch.all(out >= low) and torch.all(out < low + 1 / 32)
    assert float(out.min()) >= -0.5 and float(out.max()) < 0.5
    assert len(torch.unique(low)) == 32


def _toy_sequences(batch: int, length: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (batch, length - 1, 1)).astype(np.float32)
    xs = np.zeros((batch, length))
    xs[:, 0] = rng.uniform(-1, 1, batch)
    for t in range(1, length):
        xs[:, t] = np.clip(xs[:, t - 1] + STEP * actions[:, t - 1, 0], -1, 1)
    frames = torch.as_tensor(np.stack([[draw(x) for x in row] for row in xs]))
    rewards = torch.as_tensor(-np.abs(xs[:, 1:] - 0.6), dtype=torch.float32)
    return frames, torch.as_tensor(actions), rewards


def test_rssm_elbo_falls_on_a_toy_image_sequence() -> None:
    gen = torch.Generator().manual_seed(0)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(0)
        model = WorldModel((1, 16, 16), 1, deter=32, stoch=8, hidden=32, min_std=0.1, generator=gen)
    optimiser = torch.optim.Adam(model.parameters(), 1e-3, eps=1e-4)
    frames, actions, rewards = _toy_sequences(6, 8)
    mask = torch.ones(6, 8)
    mask[0, 5:] = 0.0  # one chunk padded past its episode's end

    def negative_elbo() -> float:  # without free nats, on fixed noise
        gen.manual_seed(123)
        with torch.no_grad():
            _, m = model.loss(preprocess(frames, 5, gen), actions, rewards, mask, free_nats=0.0)
        return m["image_nll"] + m["reward_nll"] + m["kl"]

    before = negative_elbo()
    for _ in range(25):
        loss, _ = model.loss(preprocess(frames, 5, gen), actions, rewards, mask, free_nats=3.0)
        assert loss.item() >= 3.0  # free nats: the KL term never falls below them
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert negative_elbo() < 0.8 * before


def test_padding_does_not_reach_the_loss() -> None:
    gen = torch.Generator().manual_seed(0)
    model = WorldModel((1, 16, 16), 1, deter=16, stoch=4, hidden=16, min_std=0.1, generator=gen)
    frames, actions, rewards = _toy_sequences(2, 6)
    mask = torch.ones(2, 6)
    mask[1, 3:] = 0.0
    garbage = frames.clone()
    garbage[1, 3:] = 255 - garbage[1, 3:]
    junk_actions, junk_rewards = actions.clone(), rewards.clone()
    junk_actions[1, 2:], junk_rewards[1, 2:] = 0.9, 5.0
    losses = []
    for f, a, r in ((frames, actions, rewards), (garbage, junk_actions, junk_rewards)):
        gen.manual_seed(7)
        losses.append(model.loss(preprocess(f, 5, gen), a, r, mask, free_nats=3.0)[0])
    torch.testing.assert_close(losses[0], losses[1])


@pytest.mark.parametrize("seed_episodes", [2, 0])
def test_smoke_run_seeds_then_trains_after_every_episode(seed_episodes: int) -> None:
    cfg = {**PRESETS["smoke"], "seed_episodes": seed_episodes}
    agent = PlanetAgent(context(cfg))
    assert isinstance(agent, BaselineAgent)
    log = drive(agent, DotEnv(goal=2.0, max_steps=40), episodes=6)  # an unreachable goal: no early ends
    assert log.env_steps == 240 and agent.steps == agent.replay.transitions == 120
    trained = [loss for loss in log.losses if loss]
    assert len(trained) == 6 - max(seed_episodes, 1) + 1  # one report per episode once seeding is done (no data before)
    assert agent.updates == len(trained) * cfg["collect_interval"]
    assert all(np.isfinite(v) for loss in trained for v in loss.values())
    assert all(np.all(np.abs(a) <= 1.0) for a in log.actions)


def test_state_dict_round_trip_resumes_exactly(tmp_path) -> None:
    ctx = context(PRESETS["smoke"])
    agent = PlanetAgent(ctx)
    drive(agent, DotEnv(max_steps=12), episodes=2)
    assert agent.updates > 0
    path = save_tree(tmp_path / "planet.safetensors", agent.state_dict())
    resumed = PlanetAgent(ctx)
    resumed.load_state_dict(load_tree(path, remedy="rerun"))
    twin = copy.deepcopy(agent)
    for train in (True, False):  # a training episode (planning + noise + updates), then an evaluation
        a = drive(twin, DotEnv(max_steps=12), episodes=1, train=train)
        b = drive(resumed, DotEnv(max_steps=12), episodes=1, train=train)
        assert np.array_equal(np.stack(a.actions), np.stack(b.actions))
        assert a.losses == b.losses
    with pytest.raises(ValueError, match="top_k"):
        PlanetAgent(context(PRESETS["smoke"], top_k=100))


# ------------------------------------------------------------------------------------------- end to end
# PlaNet trained from pixels on the dot env, small enough for a test: it must plan well above random and its
# world model must predict frames open loop better than copying the last one.

LEARNER = {
    **PRESETS["smoke"],
    "action_repeat": 1,
    "seed_episodes": 3,
    "collect_interval": 40,
    "batch_size": 8,
    "chunk_length": 10,
    "horizon": 6,
    "candidates": 100,
    "iterations": 4,
    "top_k": 10,
}
TRAINING_EPISODES = 10


@pytest.fixture(scope="module")
def trained_planet(one_thread: None) -> tuple[PlanetAgent, float]:
    agent = PlanetAgent(context(LEARNER))
    untrained = float(np.mean(drive(agent, DotEnv(), episodes=3, train=False).returns))
    drive(agent, DotEnv(), episodes=TRAINING_EPISODES)
    return agent, untrained


def test_planet_learns_to_reach_the_goal_from_pixels(trained_planet: tuple[PlanetAgent, float]) -> None:
    agent, untrained = trained_planet
    # updates start after the last seed episode, as in the smoke run above
    assert agent.updates == (TRAINING_EPISODES - LEARNER["seed_episodes"] + 1) * LEARNER["collect_interval"]
    learned = float(np.mean(drive(agent, DotEnv(), episodes=3, train=False).returns))
    random = float(np.mean(_random_returns(DotEnv(), 20)))
    optimal = -sum(1.4 - STEP * k for k in range(1, 6))  # full speed to the goal: -3.25
    print(f"returns: optimal {optimal:.2f}, learned {learned:.2f}, untrained {untrained:.2f}, random {random:.2f}")
    # "well above random": at least two thirds of the way from random to optimal, and above the untrained planner
    assert learned > random + 2 / 3 * (optimal - random)
    assert learned > untrained + 1 / 3 * (optimal - untrained)


def test_planet_predicts_frames_open_loop_better_than_copying(trained_planet: tuple[PlanetAgent, float]) -> None:
    """Filter 3 frames of a random-action sequence from the training start, predict the next 8 open loop."""
    agent, _ = trained_planet
    model, gen = agent.model, torch.Generator().manual_seed(5)
    rng = np.random.default_rng(5)
    context_frames, horizon = 3, 8
    model_errors, copy_errors = [], []
    for _ in range(4):
        env = DotEnv(max_steps=50)
        frames = [env.reset()[0]]
        actions = rng.uniform(-1, 1, (context_frames + horizon, 1)).astype(np.float32)
        for a in actions[1:]:  # frame t follows action t; the first frame enters with a zero action
            frames.append(env.step(a)[0])
        seen = preprocess(torch.as_tensor(np.stack(frames)), LEARNER["bit_depth"], gen)
        with torch.no_grad():
            state = model.initial(1)
            for t in range(context_frames):
                action = torch.zeros(1, 1) if t == 0 else torch.as_tensor(actions[t])[None]
                state = model.filter(state, action, seen[t][None])
            predicted = model.imagine_frames(state, torch.as_tensor(actions[context_frames:])[None])[0]
        truth = seen[context_frames:]
        model_errors.append((predicted - truth).pow(2).mean().item())
        copy_errors.append((seen[context_frames - 1].expand_as(truth) - truth).pow(2).mean().item())
    model_error, copy_error = float(np.mean(model_errors)), float(np.mean(copy_errors))
    print(f"open-loop MSE over {horizon} frames: model {model_error:.4f}, copy-last {copy_error:.4f}")
    assert model_error < 0.5 * copy_error
