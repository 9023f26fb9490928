"""PlaNet (Hafner et al., ICML 2019) as a baseline agent: an RSSM world model and CEM planning in it.

Written in plain torch (:mod:`lvspc_baselines.rssm`, :mod:`lvspc_baselines.cem`); mbrl-lib's PlaNet pins
old gymnasium and hydra and is no faster. The training loop is PlaNet's: ``seed_episodes`` episodes of
uniform random actions, then after every episode ``collect_interval`` updates on ``batch_size`` chunks of
``chunk_length`` frames; while collecting, the agent plans every decision with CEM from its filtered
belief and adds Gaussian exploration noise (std ``exploration_noise`` in the unit action box).

Presets: ``paper`` is PlaNet's (RSSM 200/30, min std 0.1, free nats 3, 5-bit frames, 5 seed episodes,
C = 100 updates of 50 × 50, Adam 1e-3 with ε 1e-4 and clipping at 1000, CEM horizon 12 × 1000 candidates
× 10 iterations, top 100, noise 0.3) with action repeat 8, PlaNet's cartpole value. Keep it Simple planned
its PlaNet with horizon 40 (``--set horizon=40``). A tether episode of 100 steps is only 13 decisions at
repeat 8, so most of a 50-frame chunk is padding there; chunks never cross an episode's end.
``quick`` fits a 2-core CPU: action repeat 4 (25 decisions per tether episode), 16 × 16 chunks, 20 updates
per episode, CEM 200 candidates × 5 iterations, top 20. ``smoke`` checks the plumbing in seconds; it plans
from its first episode (no seed episode), since one episode is already half of its two.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

import numpy as np
import torch
from pydantic import Field, model_validator
from torch import nn

from lvspc_core.contracts.specs import BaselineContext

from lvspc_baselines.agent import Hyperparameters, PixelAgent, validated
from lvspc_baselines.cem import CemSettings, plan
from lvspc_baselines.rssm import LatentState, WorldModel, preprocess


class PlanetConfig(Hyperparameters):
    """PlaNet's hyperparameters; the defaults are the ``paper`` preset."""

    action_repeat: int = Field(8, ge=1, description="env steps per decision (PlaNet: 8 for cartpole)")
    deter_dim: int = Field(200, ge=1, description="GRU state units")
    stoch_dim: int = Field(30, ge=1, description="stochastic state units")
    hidden_dim: int = Field(200, ge=1, description="units of the RSSM's and reward model's hidden layers")
    min_std: float = Field(0.1, gt=0, description="floor on the prior's and posterior's std")
    free_nats: float = Field(3.0, ge=0, description="KL per step below this costs nothing")
    bit_depth: int = Field(5, ge=1, le=8, description="frames are quantised to this many bits")
    seed_episodes: int = Field(5, ge=0, description="episodes of uniform random actions before training (0: plan from the first)")
    collect_interval: int = Field(100, ge=1, description="updates after each training episode (C)")
    batch_size: int = Field(50, ge=1, description="chunks per update (B)")
    chunk_length: int = Field(50, ge=2, description="frames per chunk (L)")
    lr: float = Field(1e-3, gt=0)
    adam_eps: float = Field(1e-4, gt=0)
    grad_clip_norm: float = Field(1000.0, gt=0)
    exploration_noise: float = Field(0.3, ge=0, description="std of the Gaussian noise on planned actions")
    horizon: int = Field(12, ge=1, description="CEM planning horizon (decisions)")
    candidates: int = Field(1000, ge=1, description="CEM action sequences per iteration")
    iterations: int = Field(10, ge=1, description="CEM iterations per decision")
    top_k: int = Field(100, ge=2, description="CEM elite sequences refitting the Gaussian")
    replay_capacity: int = Field(1_000_000, ge=1, description="transitions kept")

    @model_validator(mode="after")
    def _elite_fits(self) -> Self:
        if self.top_k > self.candidates:
            raise ValueError(f"top_k ({self.top_k}) must not exceed candidates ({self.candidates})")
        return self


PRESETS: dict[str, dict[str, Any]] = {
    "paper": PlanetConfig().model_dump(),
    "quick": PlanetConfig(
        action_repeat=4, batch_size=16, chunk_length=16, collect_interval=20, candidates=200, iterations=5, top_k=20
    ).model_dump(),
    "smoke": PlanetConfig(
        action_repeat=2,
        deter_dim=32,
        stoch_dim=8,
        hidden_dim=32,
        seed_episodes=0,
        collect_interval=2,
        batch_size=4,
        chunk_length=8,
        horizon=4,
        candidates=16,
        iterations=2,
        top_k=4,
    ).model_dump(),
}



def warmup_steps(hyperparameters: Mapping[str, Any], time_limit: int) -> int:
    """Env steps of uniform random actions before the first update: at most ``seed_episodes`` full episodes."""
    return int(hyperparameters["seed_episodes"]) * time_limit


class PlanetAgent(PixelAgent):
    """PlaNet as a :class:`~lvspc_core.contracts.specs.BaselineAgent` (see the module docstring)."""

    algorithm = "planet"
    architecture_fields = ("deter_dim", "stoch_dim", "hidden_dim")

    def __init__(self, ctx: BaselineContext) -> None:
        cfg = validated(PlanetConfig, ctx.hyperparameters, self.algorithm)
        super().__init__(ctx, cfg.action_repeat, cfg.replay_capacity)
        self.cfg = cfg
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(ctx.seed)
            self.model = WorldModel(
                self.frame_shape,  # type: ignore[arg-type]
                self.action_dim,
                cfg.deter_dim,
                cfg.stoch_dim,
                cfg.hidden_dim,
                cfg.min_std,
                self.generator,
            )
        self.model.to(self.device)
        self.optimiser = torch.optim.Adam(self.model.parameters(), cfg.lr, eps=cfg.adam_eps)
        self._belief = self.model.initial(1)
        self.cem = CemSettings(cfg.horizon, cfg.candidates, cfg.iterations, cfg.top_k)

    # ----------------------------------------------------------------------------------------- acting

    def _tensor_frame(self, frame: np.ndarray) -> torch.Tensor:
        return preprocess(torch.as_tensor(frame, device=self.device)[None], self.cfg.bit_depth, self.generator)

    def _begin(self, frame: np.ndarray) -> None:
        self._belief = self.model.initial(1)
        self._enter(np.zeros(self.action_dim, dtype=np.float32), frame)

    def _enter(self, action: np.ndarray, frame: np.ndarray) -> None:
        with torch.no_grad():
            a = torch.as_tensor(action, device=self.device)[None]
            self._belief = self.model.filter(self._belief, a, self._tensor_frame(frame))

    def _policy(self, explore: bool) -> np.ndarray:
        cfg = self.cfg
        if explore and self.episodes < cfg.seed_episodes:
            return self._random_action()
        action = plan(self.model, self._belief, self.action_dim, self.cem, self.generator)
        if explore:
            noise = torch.randn(action.shape, generator=self.generator, device=self.device)
            action = action + cfg.exploration_noise * noise
        return action.cpu().numpy()

    @property
    def belief(self) -> LatentState:
        return self._belief

    # ----------------------------------------------------------------------------------------- learning

    def _after_step(self) -> dict[str, float]:
        return {}

    def _after_episode(self) -> dict[str, float]:
        if self.episodes < self.cfg.seed_episodes:
            return {}
        totals: dict[str, float] = {}
        for _ in range(self.cfg.collect_interval):
            for key, value in self.update().items():
                totals[key] = totals.get(key, 0.0) + value
        return {key: value / self.cfg.collect_interval for key, value in totals.items()}

    def update(self) -> dict[str, float]:
        """One gradient step on the negative ELBO of a batch of replay chunks."""
        cfg = self.cfg
        batch = self.replay.sample_chunks(cfg.batch_size, cfg.chunk_length, self.cpu_generator)
        frames = preprocess(torch.as_tensor(batch.frames, device=self.device), cfg.bit_depth, self.generator)
        actions, rewards, mask = (
            torch.as_tensor(x, device=self.device) for x in (batch.actions, batch.rewards, batch.mask)
        )
        loss, metrics = self.model.loss(frames, actions, rewards, mask, cfg.free_nats)
        self.optimiser.zero_grad(set_to_none=True)
        loss.backward()
        grad_norm = nn.utils.clip_grad_norm_(self.model.parameters(), cfg.grad_clip_norm)
        self.optimiser.step()
        self.updates += 1
        return {"loss": loss.item(), **metrics, "grad_norm": float(grad_norm)}

    # ----------------------------------------------------------------------------------------- state

    def _modules(self) -> dict[str, nn.Module]:
        return {"model": self.model}

    def _optimisers(self) -> dict[str, torch.optim.Optimizer]:
        return {"model": self.optimiser}
