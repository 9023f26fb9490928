"""CURL (Srinivas, Laskin & Abbeel, ICML 2020): SAC from pixels with a contrastive auxiliary loss.

Written here in plain torch, following the structure of the authors' reference code (``curl_sac.py``):

* **Encoder** — the LVSPC member's conv trunk (:mod:`lvspc_baselines.encoder`) over ``frame_stack``
  stacked frames, then CURL's linear layer to ``latent_dim`` and LayerNorm. The critic owns it; the critic
  target holds an EMA copy, which is also CURL's momentum **key encoder** (τ = ``encoder_tau``).
* **Contrastive loss** — InfoNCE with a bilinear similarity ``z_aᵀ W z_k`` between two random crops of the
  same stacked observations (the anchor is the very crop the critic trains on), the other samples of the
  batch as negatives. Its gradient trains the encoder and W; the critic loss trains the encoder too.
* **Actor** — on the conv features **detached** (CURL's ``detach_encoder``), so the actor's loss never
  moves the shared trunk; its own linear + LayerNorm head sits on them, as the reference code's actor does.
* **SAC** — twin Q-functions and their Polyak targets (τ = ``critic_tau``, every
  ``critic_target_update_every`` updates), tanh-squashed Gaussian actor (updated every
  ``actor_update_every``), learned temperature (target entropy −|A|). One gradient update per decision
  once ``init_steps`` decisions of uniform random actions are stored.

**Augmentation: pad-and-random-crop.** CURL renders 100×100 and crops 84×84. An lvspc env renders only its
own frame size (64×64) and the perception trunk expects it, so here each stacked observation is padded by
``crop_pad`` pixels (edge replicated) and cropped back to its size at a random offset — a random shift of
up to ±``crop_pad`` pixels, the same crop for every frame of the stack. Acting uses the uncropped frame,
which has the training size, so no centre crop is needed.

**Why not stable-baselines3's SAC.** SB3's ``CnnPolicy`` trains a shared encoder through the actor's loss
(the opposite of CURL) or gives actor and critic separate encoders; CURL needs the critic's encoder trained
by the critic and contrastive losses, a key encoder tied to the critic target, and the actor on detached
features. A subclass would replace ``train()`` and the policy's feature flow — all of SAC that matters — and
SB3's saving is pickle-based, which lvspc never loads. What would be left from SB3 is a replay buffer that
stores every stacked frame twice. Nothing is taken from a library except torch.

Two deliberate differences from the reference code: its contrastive step updates the encoder through two
Adam optimisers at once (``encoder_optimizer`` and ``cpc_optimizer`` both hold it), here one optimiser holds
W and the encoder; and its convs get delta-orthogonal init, here they keep PyTorch's default as the LVSPC
member does (linear layers are orthogonal, as in CURL).

Presets: ``paper`` is CURL's DMC table (batch 512, lr 1e-3, critic τ 0.01, encoder τ 0.05, actor and target
updates every 2, initial temperature 0.1, replay 100k, latent 50, discount 0.99, 1000 initial random steps,
frame stack 3) with action repeat 8, CURL's value for cartpole, the DMC task closest to the tethered mass.
``dmc`` is CURL's released code on DMC cartpole: batch 128, CURL's own encoder (32 filters, strides 2-1-1-1)
and random 84×84 crops of 100×100 frames (the ``dmc_*_100`` envs of ``lvspc-dmc``). ``quick`` is sized for a
2-core CPU: batch 128, 20k replay, 150 initial steps, and action repeat 4 (CURL's
value for most DMC tasks: a 100-step tether episode is 25 decisions of 0.2 s). ``smoke`` checks the
plumbing in seconds. Each preset's warm-up is at most 10 % of its harness preset's env-step budget on every
installed env (:func:`warmup_steps`; CURL's own 1,000 decisions at repeat 8 are 8 % of its 100k-step
benchmark), except ``paper``'s, which keeps CURL's 1,000 and so needs 800 episodes of 100 steps: the
harness refuses a shorter run.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from typing import Any, Literal

import numpy as np
import torch
import torch.nn.functional as F
from pydantic import Field
from torch import Tensor, nn

from lvspc_core.contracts.specs import BaselineContext

from lvspc_baselines.agent import Hyperparameters, PixelAgent, soft_update, validated
from lvspc_baselines.encoder import ENCODERS, ConvTrunk


class CurlConfig(Hyperparameters):
    """CURL's hyperparameters; the defaults are the ``paper`` preset."""

    action_repeat: int = Field(8, ge=1, description="env steps per decision (CURL: 8 for cartpole)")
    frame_stack: int = Field(3, ge=1, description="frames stacked as the encoder's input channels")
    crop_pad: int = Field(4, ge=0, description="random shift of up to this many pixels (pad, then crop); with crop_size 0")
    crop_size: int = Field(
        0, ge=0, description="0: pad-and-shift frames at their size; N: CURL's random NxN crops of larger frames, centre crop when acting"
    )
    encoder: Literal["lvspc", "curl"] = Field("lvspc", description="conv trunk: the LVSPC member's, or CURL's released one")
    latent_dim: int = Field(50, ge=1, description="encoder output (after linear + LayerNorm)")
    hidden_dim: int = Field(1024, ge=1, description="units of the actor's and Q-functions' two hidden layers")
    batch_size: int = Field(512, ge=2, description="transitions per update (also the contrastive batch)")
    replay_capacity: int = Field(100_000, ge=1, description="transitions kept")
    init_steps: int = Field(1000, ge=1, description="decisions of uniform random actions before updates start")
    discount: float = Field(0.99, gt=0, le=1)
    critic_lr: float = Field(1e-3, gt=0)
    critic_beta: float = Field(0.9, ge=0, lt=1, description="Adam β₁ of the critic")
    critic_tau: float = Field(0.01, gt=0, le=1, description="Polyak rate of the target Q-functions")
    encoder_tau: float = Field(0.05, gt=0, le=1, description="Polyak rate of the key (target) encoder")
    critic_target_update_every: int = Field(2, ge=1, description="updates between target updates")
    actor_lr: float = Field(1e-3, gt=0)
    actor_beta: float = Field(0.9, ge=0, lt=1, description="Adam β₁ of the actor")
    actor_update_every: int = Field(2, ge=1, description="updates between actor and temperature updates")
    actor_log_std_min: float = -10.0
    actor_log_std_max: float = 2.0
    encoder_lr: float = Field(1e-3, gt=0, description="contrastive step (encoder + W); CURL uses 2e-4 on cheetah")
    init_temperature: float = Field(0.1, gt=0)
    alpha_lr: float = Field(1e-4, gt=0)
    alpha_beta: float = Field(0.5, ge=0, lt=1, description="Adam β₁ of the temperature")


#: CURL at its published setting on DMC cartpole (the released code, ``scripts/run.sh`` and ``train.py``'s
#: defaults; docs/baselines.md, "The dmc preset", lists each value beside the released one): 100×100 frames
#: cropped to 84×84, CURL's encoder, batch 128, action repeat 8, 1,000 random decisions before updates.
DMC = CurlConfig(batch_size=128, crop_size=84, encoder="curl")
PRESETS: dict[str, dict[str, Any]] = {
    "dmc": DMC.model_dump(),
    "paper": CurlConfig().model_dump(),
    "quick": CurlConfig(action_repeat=4, batch_size=128, replay_capacity=20_000, init_steps=150).model_dump(),
    "smoke": CurlConfig(
        action_repeat=2, batch_size=16, replay_capacity=2_000, init_steps=2, hidden_dim=64
    ).model_dump(),
}


def warmup_steps(hyperparameters: Mapping[str, Any], time_limit: int) -> int:
    """Env steps of uniform random actions before the first update: ``init_steps`` decisions, each
    ``action_repeat`` steps (fewer only where an episode ends inside one)."""
    return int(hyperparameters["init_steps"]) * int(hyperparameters["action_repeat"])


# --------------------------------------------------------------------------------------------- networks


def _orthogonal(module: nn.Module) -> None:
    if isinstance(module, nn.Linear):
        nn.init.orthogonal_(module.weight)
        nn.init.zeros_(module.bias)


def _mlp(inputs: int, hidden: int, outputs: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Linear(inputs, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, outputs)
    )


class Encoder(nn.Module):
    """Stacked frames in [0, 1] → latent ``z`` (conv trunk, linear, LayerNorm)."""

    def __init__(self, in_channels: int, height: int, width: int, latent_dim: int, encoder: str = "lvspc") -> None:
        super().__init__()
        stack, channels = ENCODERS[encoder]
        self.trunk = ConvTrunk(in_channels, height, width, channels, stack)
        self.fc = nn.Linear(self.trunk.out_features, latent_dim)
        self.ln = nn.LayerNorm(latent_dim)

    def head(self, conv_features: Tensor) -> Tensor:
        return self.ln(self.fc(conv_features))

    def forward(self, obs: Tensor, detach_trunk: bool = False) -> Tensor:
        h = self.trunk(obs)
        return self.head(h.detach() if detach_trunk else h)


class Critic(nn.Module):
    """The encoder and twin Q-functions on ``[z, a]``."""

    def __init__(self, encoder: Encoder, latent_dim: int, action_dim: int, hidden: int) -> None:
        super().__init__()
        self.encoder = encoder
        self.q1 = _mlp(latent_dim + action_dim, hidden, 1)
        self.q2 = _mlp(latent_dim + action_dim, hidden, 1)

    def q_values(self, z: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        za = torch.cat([z, action], dim=1)
        return self.q1(za).squeeze(1), self.q2(za).squeeze(1)

    def forward(self, obs: Tensor, action: Tensor) -> tuple[Tensor, Tensor]:
        return self.q_values(self.encoder(obs), action)


class Actor(nn.Module):
    """Detached conv features → (mean, log std) of the pre-tanh Gaussian, log std squashed into bounds."""

    def __init__(self, conv_features: int, cfg: CurlConfig, action_dim: int) -> None:
        super().__init__()
        self.fc = nn.Linear(conv_features, cfg.latent_dim)
        self.ln = nn.LayerNorm(cfg.latent_dim)
        self.mlp = _mlp(cfg.latent_dim, cfg.hidden_dim, 2 * action_dim)
        self.log_std_min, self.log_std_max = cfg.actor_log_std_min, cfg.actor_log_std_max

    def forward(self, conv_features: Tensor) -> tuple[Tensor, Tensor]:
        mu, log_std = self.mlp(self.ln(self.fc(conv_features))).chunk(2, dim=-1)
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(log_std) + 1)
        return mu, log_std


def squashed_sample(mu: Tensor, log_std: Tensor, noise: Tensor) -> tuple[Tensor, Tensor]:
    """``a = tanh(μ + σ ε)`` and its log-density (Gaussian log-density minus the tanh Jacobian)."""
    u = mu + noise * log_std.exp()
    log_prob = (-0.5 * noise.pow(2) - log_std).sum(-1) - 0.5 * math.log(2 * math.pi) * noise.shape[-1]
    action = torch.tanh(u)
    return action, log_prob - torch.log(F.relu(1 - action.pow(2)) + 1e-6).sum(-1)


class Bilinear(nn.Module):
    """CURL's similarity ``z_aᵀ W z_k``; logits shifted by their row maximum for a stable softmax."""

    def __init__(self, latent_dim: int) -> None:
        super().__init__()
        self.W = nn.Parameter(torch.rand(latent_dim, latent_dim))

    def forward(self, anchors: Tensor, keys: Tensor) -> Tensor:
        logits = anchors @ (self.W @ keys.T)
        return logits - logits.max(dim=1, keepdim=True).values


class Temperature(nn.Module):
    def __init__(self, initial: float) -> None:
        super().__init__()
        self.log_alpha = nn.Parameter(torch.tensor(math.log(initial)))


def pad_and_crop(images: Tensor, pad: int, generator: torch.Generator) -> Tensor:
    """uint8 ``[B, C, H, W]`` → float ``[B, C, H, W]`` in [0, 1], each shifted by its own random offset.

    The window of an edge-replicated pad is a gather with clamped indices (rows, then columns), done on the
    uint8 frames: 3× faster than padding in float and indexing all four axes at once (5 against 15 ms for
    128 stacks of 9 × 64 × 64 on 2 CPU threads), with the same values."""
    if pad == 0:
        return images.float() / 255.0
    b, c, h, w = images.shape
    dy, dx = (torch.randint(2 * pad + 1, (2, b), generator=generator, device=generator.device)).to(images.device)
    rows = (dy[:, None] - pad + torch.arange(h, device=images.device)).clamp_(0, h - 1)
    cols = (dx[:, None] - pad + torch.arange(w, device=images.device)).clamp_(0, w - 1)
    shifted = images.gather(2, rows[:, None, :, None].expand(b, c, h, w))
    return shifted.gather(3, cols[:, None, None, :].expand(b, c, h, w)).float() / 255.0


def random_crop(images: Tensor, size: int, generator: torch.Generator) -> Tensor:
    """uint8 ``[B, C, H, W]`` → float ``[B, C, size, size]`` in [0, 1]: each stack's own random window (CURL's
    ``random_crop``: 84×84 windows of 100×100 renders, the same window for every frame of a stack)."""
    b, c, h, w = images.shape
    dy = torch.randint(h - size + 1, (b,), generator=generator, device=generator.device).to(images.device)
    dx = torch.randint(w - size + 1, (b,), generator=generator, device=generator.device).to(images.device)
    window = torch.arange(size, device=images.device)
    rows, cols = dy[:, None] + window, dx[:, None] + window
    cropped = images.gather(2, rows[:, None, :, None].expand(b, c, size, w))
    return cropped.gather(3, cols[:, None, None, :].expand(b, c, size, size)).float() / 255.0


# --------------------------------------------------------------------------------------------- the agent


class CurlAgent(PixelAgent):
    """CURL as a :class:`~lvspc_core.contracts.specs.BaselineAgent` (see the module docstring)."""

    algorithm = "curl"
    architecture_fields = ("frame_stack", "latent_dim", "hidden_dim", "encoder", "crop_size")

    def __init__(self, ctx: BaselineContext) -> None:
        cfg = validated(CurlConfig, ctx.hyperparameters, self.algorithm)
        super().__init__(ctx, cfg.action_repeat, cfg.replay_capacity)
        self.cfg = cfg
        c, h, w = self.frame_shape
        if cfg.crop_size >= min(h, w):
            raise ValueError(
                f"curl: crop_size {cfg.crop_size} leaves no room to crop {h}x{w} frames; use an env rendered larger "
                "(CURL crops 84 from 100: the dmc_*_100 envs) or --set crop_size=0"
            )
        side_h, side_w = (cfg.crop_size, cfg.crop_size) if cfg.crop_size else (h, w)  # what the encoder sees
        k = self.action_dim
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(ctx.seed)
            encoder = Encoder(cfg.frame_stack * c, side_h, side_w, cfg.latent_dim, cfg.encoder)
            self.critic = Critic(encoder, cfg.latent_dim, k, cfg.hidden_dim)
            self.actor = Actor(self.critic.encoder.trunk.out_features, cfg, k)
            for module in (self.critic.encoder.fc, self.critic.q1, self.critic.q2, self.actor):
                module.apply(_orthogonal)
            self.bilinear = Bilinear(cfg.latent_dim)
        self.critic_target = copy.deepcopy(self.critic)
        self.temperature = Temperature(cfg.init_temperature)
        for module in self._modules().values():
            module.to(self.device)
        for p in self.critic_target.parameters():
            p.requires_grad_(False)
        self.critic_optimiser = torch.optim.Adam(
            self.critic.parameters(), cfg.critic_lr, betas=(cfg.critic_beta, 0.999)
        )
        self.actor_optimiser = torch.optim.Adam(self.actor.parameters(), cfg.actor_lr, betas=(cfg.actor_beta, 0.999))
        self.temperature_optimiser = torch.optim.Adam(
            self.temperature.parameters(), cfg.alpha_lr, betas=(cfg.alpha_beta, 0.999)
        )
        self.contrastive_optimiser = torch.optim.Adam(
            [*self.bilinear.parameters(), *self.critic.encoder.parameters()], cfg.encoder_lr
        )
        self.target_entropy = -float(k)
        self._stack = np.zeros((cfg.frame_stack * c, h, w), dtype=np.uint8)

    @property
    def stacked(self) -> np.ndarray:
        """The stacked frames the policy sees now (oldest first)."""
        return self._stack

    @property
    def alpha(self) -> Tensor:
        return self.temperature.log_alpha.exp()

    # ----------------------------------------------------------------------------------------- acting

    def _begin(self, frame: np.ndarray) -> None:
        self._stack = np.concatenate([frame] * self.cfg.frame_stack)

    def _enter(self, action: np.ndarray, frame: np.ndarray) -> None:
        self._stack = np.concatenate([self._stack[frame.shape[0] :], frame])

    def _policy(self, explore: bool) -> np.ndarray:
        if explore and self.steps < self.cfg.init_steps:
            return self._random_action()
        with torch.no_grad():
            obs = torch.as_tensor(self._centre_crop(self._stack), device=self.device)[None].float() / 255.0
            mu, log_std = self.actor(self.critic.encoder.trunk(obs))
            if not explore:
                return torch.tanh(mu)[0].cpu().numpy()
            action, _ = squashed_sample(mu, log_std, self._noise(mu.shape))
            return action[0].cpu().numpy()

    def _centre_crop(self, stack: np.ndarray) -> np.ndarray:
        """The stack as the encoder sees it when acting: whole, or its centre window (CURL's
        ``center_crop_image``)."""
        size = self.cfg.crop_size
        if not size:
            return stack
        top, left = (stack.shape[1] - size) // 2, (stack.shape[2] - size) // 2
        return stack[:, top : top + size, left : left + size]

    def augment(self, images: Tensor) -> Tensor:
        """A training batch's augmentation: CURL's random crop (``crop_size``) or a random shift (``crop_pad``)."""
        if self.cfg.crop_size:
            return random_crop(images, self.cfg.crop_size, self.generator)
        return pad_and_crop(images, self.cfg.crop_pad, self.generator)

    def _noise(self, shape: torch.Size) -> Tensor:
        return torch.randn(shape, generator=self.generator, device=self.device)

    # ----------------------------------------------------------------------------------------- learning

    def _after_step(self) -> dict[str, float]:
        return self.update() if self.steps >= self.cfg.init_steps else {}

    def _after_episode(self) -> dict[str, float]:
        return {}

    def update(self) -> dict[str, float]:
        """One CURL update on a replay batch: critic, then (when due) actor + temperature and the targets,
        then the contrastive step — the reference code's order."""
        cfg = self.cfg
        batch = self.replay.sample_transitions(cfg.batch_size, cfg.frame_stack, self.cpu_generator)
        obs_u8 = torch.as_tensor(batch.observations, device=self.device)
        next_u8 = torch.as_tensor(batch.next_observations, device=self.device)
        obs, positives, next_obs = self.augment(obs_u8), self.augment(obs_u8), self.augment(next_u8)
        actions, rewards, not_done = (
            torch.as_tensor(x, device=self.device) for x in (batch.actions, batch.rewards, batch.not_done)
        )
        losses = self.update_critic(obs, actions, rewards, next_obs, not_done)
        if self.updates % cfg.actor_update_every == 0:
            losses |= self.update_actor_and_temperature(obs)
        if self.updates % cfg.critic_target_update_every == 0:
            self.update_targets()
        losses |= self.update_contrastive(obs, positives)
        self.updates += 1
        return losses

    def bellman_target(self, rewards: Tensor, next_obs: Tensor, not_done: Tensor) -> Tensor:
        """``r + γ (1 − done) [min Q̄(s', a') − α log π(a'|s')]``, ``a' ~ π(·|s')``, Q̄ the target critic."""
        with torch.no_grad():
            mu, log_std = self.actor(self.critic.encoder.trunk(next_obs))
            next_action, log_pi = squashed_sample(mu, log_std, self._noise(mu.shape))
            q1, q2 = self.critic_target(next_obs, next_action)
            value = torch.min(q1, q2) - self.alpha * log_pi
            return rewards + not_done * self.cfg.discount * value

    def update_critic(
        self, obs: Tensor, actions: Tensor, rewards: Tensor, next_obs: Tensor, not_done: Tensor
    ) -> dict[str, float]:
        target = self.bellman_target(rewards, next_obs, not_done)
        q1, q2 = self.critic(obs, actions)
        loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_optimiser.step()
        return {"critic_loss": loss.item()}

    def update_actor_and_temperature(self, obs: Tensor) -> dict[str, float]:
        conv = self.critic.encoder.trunk(obs).detach()
        mu, log_std = self.actor(conv)
        action, log_pi = squashed_sample(mu, log_std, self._noise(mu.shape))
        q1, q2 = self.critic.q_values(self.critic.encoder.head(conv), action)
        actor_loss = (self.alpha.detach() * log_pi - torch.min(q1, q2)).mean()
        self.actor_optimiser.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimiser.step()
        alpha_loss = (self.alpha * (-log_pi - self.target_entropy).detach()).mean()
        self.temperature_optimiser.zero_grad(set_to_none=True)
        alpha_loss.backward()
        self.temperature_optimiser.step()
        return {"actor_loss": actor_loss.item(), "alpha_loss": alpha_loss.item(), "alpha": self.alpha.item()}

    def update_targets(self) -> None:
        soft_update(self.critic_target.q1, self.critic.q1, self.cfg.critic_tau)
        soft_update(self.critic_target.q2, self.critic.q2, self.cfg.critic_tau)
        soft_update(self.critic_target.encoder, self.critic.encoder, self.cfg.encoder_tau)

    def update_contrastive(self, anchors: Tensor, positives: Tensor) -> dict[str, float]:
        """InfoNCE: each anchor's key (the key encoder on the other crop) among the batch's keys."""
        z_a = self.critic.encoder(anchors)
        with torch.no_grad():
            z_k = self.critic_target.encoder(positives)
        logits = self.bilinear(z_a, z_k)
        labels = torch.arange(logits.shape[0], device=self.device)
        loss = F.cross_entropy(logits, labels)
        self.contrastive_optimiser.zero_grad(set_to_none=True)
        loss.backward()
        self.contrastive_optimiser.step()
        accuracy = (logits.argmax(dim=1) == labels).float().mean()
        return {"curl_loss": loss.item(), "curl_accuracy": accuracy.item()}

    # ----------------------------------------------------------------------------------------- state

    def _modules(self) -> dict[str, nn.Module]:
        return {
            "critic": self.critic,
            "critic_target": self.critic_target,
            "actor": self.actor,
            "bilinear": self.bilinear,
            "temperature": self.temperature,
        }

    def _optimisers(self) -> dict[str, torch.optim.Optimizer]:
        return {
            "critic": self.critic_optimiser,
            "actor": self.actor_optimiser,
            "temperature": self.temperature_optimiser,
            "contrastive": self.contrastive_optimiser,
        }
