"""PlaNet's world model: a recurrent state-space model (RSSM) with an image decoder and a reward model.

The latent state is a deterministic GRU state ``h`` and a stochastic Gaussian state ``s``:

* deterministic path ``h_t = GRU(h_{t−1}, fc([s_{t−1}, a_{t−1}]))``;
* prior ``p(s_t | h_t)`` and posterior ``q(s_t | h_t, e_t)`` (``e_t`` the conv trunk's features of frame
  ``t``), diagonal Gaussians with a softplus std floored at ``min_std``;
* decoder ``p(o_t | h_t, s_t)`` and reward model ``p(r_t | h_t, s_t)``, unit-variance Gaussians.

Training maximises PlaNet's ELBO on sequence chunks: the reconstruction and reward log-likelihoods minus
the KL from posterior to prior, each step's KL (summed over the stochastic units) raised to ``free_nats``
when below it — no KL balancing, no overshooting. Every chunk starts from the zero state with a zero action,
as an episode does when the agent acts. Frames are preprocessed as PlaNet does: quantised to ``bit_depth``
bits, centred on 0, plus uniform dequantisation noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch.distributions import Normal, kl_divergence

from lvspc_baselines.encoder import CONV_CHANNELS, ConvTrunk, MirrorDecoder


def preprocess(frames: Tensor, bit_depth: int, generator: torch.Generator) -> Tensor:
    """uint8 frames → PlaNet's inputs in about [−0.5, 0.5]: ``bit_depth``-bit quantisation + uniform noise."""
    bins = 2**bit_depth
    quantised = torch.floor(frames.float() / 2 ** (8 - bit_depth)) / bins - 0.5
    return quantised + torch.rand(frames.shape, generator=generator, device=frames.device) / bins


@dataclass(frozen=True)
class LatentState:
    h: Tensor  # [B, deter]
    s: Tensor  # [B, stoch]

    def features(self) -> Tensor:
        return torch.cat([self.h, self.s], dim=-1)


class WorldModel(nn.Module):
    """Encoder, RSSM, decoder and reward model; plans as a :class:`~lvspc_baselines.cem.ReturnModel`."""

    def __init__(
        self,
        frame_shape: tuple[int, int, int],
        action_dim: int,
        deter: int,
        stoch: int,
        hidden: int,
        min_std: float,
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        c, height, width = frame_shape
        self.deter, self.stoch, self.min_std = deter, stoch, min_std
        self.generator = generator
        self.encoder = ConvTrunk(c, height, width, CONV_CHANNELS)
        self.state_action = nn.Linear(stoch + action_dim, hidden)
        self.gru = nn.GRUCell(hidden, deter)
        self.prior_net = nn.Sequential(nn.Linear(deter, hidden), nn.ELU(), nn.Linear(hidden, 2 * stoch))
        self.posterior_net = nn.Sequential(
            nn.Linear(deter + self.encoder.out_features, hidden), nn.ELU(), nn.Linear(hidden, 2 * stoch)
        )
        self.decoder = MirrorDecoder(deter + stoch, self.encoder)
        self.reward = nn.Sequential(
            nn.Linear(deter + stoch, hidden), nn.ReLU(), nn.Linear(hidden, hidden), nn.ReLU(), nn.Linear(hidden, 1)
        )

    # ----------------------------------------------------------------------------------------- transitions

    def initial(self, batch: int) -> LatentState:
        device = self.gru.weight_hh.device
        return LatentState(torch.zeros(batch, self.deter, device=device), torch.zeros(batch, self.stoch, device=device))

    def _gaussian(self, raw: Tensor) -> Normal:
        mean, std = raw.chunk(2, dim=-1)
        return Normal(mean, F.softplus(std) + self.min_std)

    def _sample(self, dist: Normal) -> Tensor:
        return dist.mean + dist.stddev * torch.randn(dist.mean.shape, generator=self.generator, device=dist.mean.device)

    def deterministic(self, state: LatentState, action: Tensor) -> Tensor:
        return self.gru(F.elu(self.state_action(torch.cat([state.s, action], dim=-1))), state.h)

    def prior(self, h: Tensor) -> Normal:
        return self._gaussian(self.prior_net(h))

    def posterior(self, h: Tensor, embedding: Tensor) -> Normal:
        return self._gaussian(self.posterior_net(torch.cat([h, embedding], dim=-1)))

    def filter(self, state: LatentState, action: Tensor, frame: Tensor) -> LatentState:
        """The posterior state after ``action`` led to ``frame`` (preprocessed ``[B, C, H, W]``)."""
        h = self.deterministic(state, action)
        return LatentState(h, self._sample(self.posterior(h, self.encoder(frame))))

    def imagine_returns(self, state: LatentState, actions: Tensor) -> Tensor:
        """Summed predicted rewards of ``actions [N, H, k]`` from ``state`` (batch 1), sampling the prior."""
        n = actions.shape[0]
        current = LatentState(state.h.expand(n, -1), state.s.expand(n, -1))
        total = torch.zeros(n, device=actions.device)
        for t in range(actions.shape[1]):
            h = self.deterministic(current, actions[:, t])
            current = LatentState(h, self._sample(self.prior(h)))
            total = total + self.reward(current.features()).squeeze(-1)
        return total

    def imagine_frames(self, state: LatentState, actions: Tensor) -> Tensor:
        """Open-loop frames (decoder means, preprocessed scale) of ``actions [B, H, k]`` from ``state``,
        following the prior's mean: what the model believes it will see without looking. PlaNet's own check
        of a world model (its Fig. 7) and the one that tells a model that predicts from one that copies."""
        frames = []
        current = state
        for t in range(actions.shape[1]):
            h = self.deterministic(current, actions[:, t])
            current = LatentState(h, self.prior(h).mean)
            frames.append(self.decoder(current.features()))
        return torch.stack(frames, dim=1)

    # ----------------------------------------------------------------------------------------- the ELBO

    def loss(
        self, frames: Tensor, actions: Tensor, rewards: Tensor, mask: Tensor, free_nats: float
    ) -> tuple[Tensor, dict[str, float]]:
        """Negative ELBO per step of chunks ``frames [B, L, C, H, W]`` (preprocessed), ``actions
        [B, L−1, k]``, ``rewards [B, L−1]``, ``mask [B, L]`` (0 marks padding past an episode's end)."""
        b, length = frames.shape[:2]
        embeddings = self.encoder(frames.flatten(0, 1)).view(b, length, -1)
        state = self.initial(b)
        zero = torch.zeros(b, actions.shape[-1], device=frames.device)
        features, kls = [], []
        for t in range(length):
            h = self.deterministic(state, zero if t == 0 else actions[:, t - 1])
            post = self.posterior(h, embeddings[:, t])
            kls.append(kl_divergence(post, self.prior(h)).sum(-1))
            state = LatentState(h, self._sample(post))
            features.append(state.features())
        feats = torch.stack(features, dim=1)
        recon = self.decoder(feats.flatten(0, 1)).view(frames.shape)
        image_nll = 0.5 * (recon - frames).pow(2).flatten(2).sum(-1)
        reward_nll = 0.5 * (self.reward(feats[:, 1:]).squeeze(-1) - rewards).pow(2)
        kl = torch.stack(kls, dim=1)
        steps, reward_steps = mask.sum(), mask[:, 1:].sum().clamp(min=1.0)
        image = (image_nll * mask).sum() / steps
        reward = (reward_nll * mask[:, 1:]).sum() / reward_steps
        kl_term = (kl.clamp(min=free_nats) * mask).sum() / steps
        metrics = {
            "image_nll": image.item(),
            "reward_nll": reward.item(),
            "kl": ((kl * mask).sum() / steps).item(),
        }
        return image + reward + kl_term, metrics
