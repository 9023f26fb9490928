"""CURL against hand-computed references: the Bellman backup, the EMA key encoder, the detached actor,
the contrastive task, exact resumption, a smoke run through the harness's loop, and learning the dot task
to near its optimal return (a check that the whole of SAC works, not only its parts)."""

from __future__ import annotations

import copy
import dataclasses

import numpy as np
import pytest
import torch
from baselines_toys import DotEnv, context, draw, drive, one_thread  # noqa: F401
from torch.distributions import Normal

from lvspc_core.contracts.safe_io import load_tree, save_tree
from lvspc_core.contracts.specs import BaselineAgent

from lvspc_baselines.curl import PRESETS, CurlAgent, pad_and_crop, random_crop
from lvspc_baselines.random_policy import PRESETS as RANDOM_PRESETS
from lvspc_baselines.random_policy import RandomAgent

pytestmark = pytest.mark.usefixtures("one_thread")


def _params(module: torch.nn.Module) -> list[torch.Tensor]:
    return [p.detach().clone() for p in module.parameters()]


def _same(a: list[torch.Tensor], b: list[torch.Tensor]) -> bool:
    return all(torch.equal(x, y) for x, y in zip(a, b, strict=True))


def _obs_batch(agent: CurlAgent, batch: int, seed: int = 0) -> torch.Tensor:
    xs = np.random.default_rng(seed).uniform(-1, 1, size=(batch, agent.cfg.frame_stack))
    frames = [np.concatenate([draw(x) for x in row]) for row in xs]
    return torch.as_tensor(np.stack(frames)).float() / 255.0


def test_pad_and_crop_is_a_random_shift_of_each_image() -> None:
    images = torch.randint(0, 256, (6, 2, 8, 8), dtype=torch.uint8, generator=torch.Generator().manual_seed(1))
    assert torch.equal(pad_and_crop(images, 0, torch.Generator()), images.float() / 255)
    out = pad_and_crop(images, 2, torch.Generator().manual_seed(3))
    padded = torch.nn.functional.pad(images.float(), (2, 2, 2, 2), mode="replicate") / 255
    dy, dx = torch.randint(5, (2, 6), generator=torch.Generator().manual_seed(3))  # the offsets it drew
    for b in range(6):  # each output is its own 8x8 window of its edge-padded image, the same for both channels
        assert torch.equal(out[b], padded[b, :, dy[b] : dy[b] + 8, dx[b] : dx[b] + 8]), f"image {b}"
    assert len({(int(y), int(x)) for y, x in zip(dy, dx, strict=True)}) > 1  # not one shift for the batch


def test_random_crop_takes_each_stacks_own_window() -> None:
    images = torch.randint(0, 256, (6, 2, 10, 10), dtype=torch.uint8, generator=torch.Generator().manual_seed(1))
    out = random_crop(images, 7, torch.Generator().manual_seed(3))
    gen = torch.Generator().manual_seed(3)
    dy, dx = torch.randint(4, (6,), generator=gen), torch.randint(4, (6,), generator=gen)  # the offsets it drew
    for b in range(6):  # a 7x7 window of the image itself, the same for both channels
        assert torch.equal(out[b], images[b, :, dy[b] : dy[b] + 7, dx[b] : dx[b] + 7].float() / 255), f"image {b}"
    assert len({(int(y), int(x)) for y, x in zip(dy, dx, strict=True)}) > 1


def test_curls_encoder_and_crop_see_84x84_windows_and_act_on_the_centre_one() -> None:
    """CURL's released setting: 100x100 frames, its 4-layer stride 2-1-1-1 encoder on 84x84 crops (35x35 maps of
    32 filters), and when acting the centre 84x84 window, so pixels outside it never change the action."""
    cfg = {**PRESETS["smoke"], "crop_size": 84, "encoder": "curl"}
    agent = CurlAgent(dataclasses.replace(context(cfg), observation_shape=(3, 100, 100)))
    assert agent.critic.encoder.trunk.out_features == 32 * 35 * 35
    frame = np.random.default_rng(0).integers(0, 256, size=(3, 100, 100), dtype=np.uint8)
    agent.reset(frame)
    action = agent.act(frame, explore=False)
    border = frame.copy()
    border[:, :8], border[:, 92:], border[:, :, :8], border[:, :, 92:] = 0, 255, 0, 255
    agent.reset(border)
    assert np.array_equal(agent.act(border, explore=False), action)
    centre = frame.copy()
    centre[:, 40:60, 40:60] = 255 - centre[:, 40:60, 40:60]
    agent.reset(centre)
    assert not np.array_equal(agent.act(centre, explore=False), action)
    with pytest.raises(ValueError, match="crop_size 100 leaves no room to crop 100x100 frames"):  # no augmentation
        CurlAgent(dataclasses.replace(context({**cfg, "crop_size": 100}), observation_shape=(3, 100, 100)))


def test_bellman_target_matches_a_hand_computed_backup() -> None:
    agent = CurlAgent(context(PRESETS["smoke"], seed=2))
    next_obs = _obs_batch(agent, 8)
    rewards = torch.linspace(-1.0, 0.5, 8)
    not_done = torch.tensor([1.0, 1, 0, 1, 1, 0, 1, 1])
    state = agent.generator.get_state()
    got = agent.bellman_target(rewards, next_obs, not_done)
    agent.generator.set_state(state)
    eps = torch.randn(8, 1, generator=agent.generator)  # the same draw the agent made
    with torch.no_grad():
        mu, log_std = agent.actor(agent.critic.encoder.trunk(next_obs))
        u = mu + log_std.exp() * eps
        a = torch.tanh(u)
        log_pi = Normal(mu, log_std.exp()).log_prob(u).sum(-1) - torch.log(1 - a**2).sum(-1)
        q1, q2 = agent.critic_target(next_obs, a)
        expected = rewards + not_done * 0.99 * (torch.min(q1, q2) - 0.1 * log_pi)
    torch.testing.assert_close(got, expected, rtol=1e-4, atol=1e-5)
    assert torch.equal(got[not_done == 0], rewards[not_done == 0])


def test_key_encoder_is_the_ema_of_the_query_encoder() -> None:
    agent = CurlAgent(context(PRESETS["smoke"], seed=3))
    obs = _obs_batch(agent, 16)
    agent.update_contrastive(obs, obs.flip(3))  # move the query encoder away from its copy
    agent.update_critic(obs, torch.zeros(16, 1), torch.ones(16), obs, torch.ones(16))
    query, key = _params(agent.critic.encoder), _params(agent.critic_target.encoder)
    q_online, q_target = _params(agent.critic.q1), _params(agent.critic_target.q1)
    assert not _same(query, key)
    agent.update_targets()
    for q, k, new in zip(query, key, agent.critic_target.encoder.parameters(), strict=True):
        torch.testing.assert_close(new, 0.95 * k + 0.05 * q, rtol=0, atol=1e-7)  # encoder τ = 0.05
    for q, k, new in zip(q_online, q_target, agent.critic_target.q1.parameters(), strict=True):
        torch.testing.assert_close(new, 0.99 * k + 0.01 * q, rtol=0, atol=1e-7)  # critic τ = 0.01
    assert _same(query, _params(agent.critic.encoder))


def test_only_the_critic_and_contrastive_losses_train_the_encoder() -> None:
    agent = CurlAgent(context(PRESETS["smoke"], seed=4))
    obs = _obs_batch(agent, 16)
    critic, actor = _params(agent.critic), _params(agent.actor)
    agent.update_actor_and_temperature(obs)
    assert _same(critic, _params(agent.critic)), "the actor's update moved the critic or its encoder"
    assert not _same(actor, _params(agent.actor))
    encoder = _params(agent.critic.encoder)
    agent.update_critic(obs, torch.zeros(16, 1), torch.ones(16), obs, torch.ones(16))
    assert not _same(encoder, _params(agent.critic.encoder))
    encoder = _params(agent.critic.encoder)
    agent.update_contrastive(obs, obs)
    assert not _same(encoder, _params(agent.critic.encoder))


def test_contrastive_accuracy_rises_above_chance_on_fixed_images() -> None:
    agent = CurlAgent(context(PRESETS["smoke"], seed=0, frame_stack=1, crop_pad=1))
    blocks = np.random.default_rng(0).integers(0, 256, (16, 1, 4, 4)).astype(np.uint8)
    images = torch.as_tensor(np.kron(blocks, np.ones((1, 1, 4, 4), dtype=np.uint8)))  # 16 distinct 16x16 images
    gen = agent.generator

    def accuracy() -> float:
        with torch.no_grad():
            z_a = agent.critic.encoder(pad_and_crop(images, 1, gen))
            z_k = agent.critic_target.encoder(pad_and_crop(images, 1, gen))
            return float((agent.bilinear(z_a, z_k).argmax(1) == torch.arange(16)).float().mean())

    before = accuracy()
    losses = []
    for i in range(40):
        losses.append(agent.update_contrastive(pad_and_crop(images, 1, gen), pad_and_crop(images, 1, gen))["curl_loss"])
        if i % 2 == 0:
            agent.update_targets()
    assert before <= 0.2  # chance is 1/16
    assert accuracy() >= 0.5  # on crops it never trained on
    assert np.mean(losses[-5:]) < 0.5 * np.mean(losses[:5])


def test_frames_enter_the_stack_once_in_training_and_in_evaluation() -> None:
    agent = CurlAgent(context(PRESETS["smoke"]))
    o = [draw(x) for x in (-0.5, 0.0, 0.5)]
    agent.reset(o[0])
    agent.act(o[0], explore=False)
    agent.act(o[1], explore=False)  # an evaluation: no observe()
    agent.act(o[2], explore=False)
    assert np.array_equal(agent.stacked, np.concatenate(o))
    agent.reset(o[0])
    a = agent.act(o[0], explore=True)
    agent.observe(a, -1.0, o[1], False, False)
    agent.act(o[1], explore=True)
    assert np.array_equal(agent.stacked, np.concatenate([o[0], o[0], o[1]]))
    assert agent.replay.transitions == 1  # the evaluation episode never reached the replay


def test_smoke_run_counts_decisions_and_updates() -> None:
    agent = CurlAgent(context(PRESETS["smoke"], init_steps=80, batch_size=8))
    assert isinstance(agent, BaselineAgent)
    log = drive(agent, DotEnv(goal=2.0, max_steps=40), episodes=6)  # an unreachable goal: no early ends
    assert log.env_steps == 240 and log.decisions == 120
    assert agent.steps == agent.replay.transitions == 120
    assert agent.updates == 120 - 80 + 1
    assert all(np.all(np.abs(a) <= 1.0) for a in log.actions)
    trained = [loss for loss in log.losses if loss]
    assert len(trained) == agent.updates
    assert all(np.isfinite(v) for loss in trained for v in loss.values())


def test_state_dict_round_trip_resumes_exactly(tmp_path) -> None:
    ctx = context(PRESETS["smoke"], init_steps=10, batch_size=8)
    agent = CurlAgent(ctx)
    drive(agent, DotEnv(goal=2.0, max_steps=12), episodes=3)
    assert agent.updates > 0
    path = save_tree(tmp_path / "curl.safetensors", agent.state_dict())
    resumed = CurlAgent(ctx)
    resumed.load_state_dict(load_tree(path, remedy="rerun"))
    twin = copy.deepcopy(agent)
    for evaluate in (True, False):  # the same actions, exploring and greedy
        a = drive(twin, DotEnv(max_steps=12), episodes=1, train=evaluate)
        b = drive(resumed, DotEnv(max_steps=12), episodes=1, train=evaluate)
        assert np.array_equal(np.stack(a.actions), np.stack(b.actions))
        assert a.losses == b.losses
    other = CurlAgent(context(PRESETS["smoke"], hidden_dim=32))
    with pytest.raises(ValueError, match="hidden_dim"):
        other.load_state_dict(agent.state_dict())


def test_state_dict_is_refused_mid_episode_and_bad_hyperparameters_are_named() -> None:
    agent = CurlAgent(context(PRESETS["smoke"]))
    agent.reset(draw(0.0))
    agent.observe(agent.act(draw(0.0), explore=True), 0.0, draw(0.1), False, False)
    with pytest.raises(RuntimeError, match="end_episode"):
        agent.state_dict()
    with pytest.raises(ValueError, match="batch_size"):
        CurlAgent(context(PRESETS["smoke"], batch_size="many"))
    with pytest.raises(ValueError, match="bogus"):
        CurlAgent(context(PRESETS["smoke"], bogus=1))


def test_curl_learns_to_push_the_dot_to_its_goal_near_the_optimal_return() -> None:
    """From pixels alone: the dot starts at -0.8, the goal is 0.6, a step moves it at most 0.25, so the best
    episode is 6 decisions with return -(1.15 + 0.9 + 0.65 + 0.4 + 0.15 + 0) = -3.25; uniform random actions
    score about -25 (they rarely reach the goal in 20 steps). 80 episodes are ~900 updates."""
    hp = {**PRESETS["smoke"], "action_repeat": 1, "batch_size": 32, "init_steps": 100, "hidden_dim": 64}
    agent = CurlAgent(context(hp, seed=0))
    random_return = np.mean(drive(RandomAgent(context({**RANDOM_PRESETS["smoke"], "action_repeat": 1})), DotEnv(), 20, train=False).returns)
    drive(agent, DotEnv(), 80, train=True)
    greedy = drive(agent, DotEnv(), 1, train=False)
    assert random_return < -15
    assert greedy.returns[0] > -4.0 and greedy.decisions <= 7, (greedy.returns, greedy.decisions)
