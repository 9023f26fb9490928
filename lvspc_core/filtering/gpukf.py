"""The GP-UKF (Ko & Fox 2009): an unscented Kalman filter over the simple-model state z whose transition is
the simple model plus the learned GP, ``z' ~ N(f̂_ρ(z, u) + μ_f(z, u), Q(z, u))``.

* **Predict** pushes the scaled sigma points (:mod:`.unscented`) through ``f̂_ρ`` (plus ``μ_f`` for the
  free-mean variant) and adds the process noise ``diag Q(μᶻ, u)`` evaluated at the prior mean, as in the
  paper, plus ``FilterConfig.process_noise_floor``. Without a GP (episode 1, ``no-gp``) Q is the floor.
* **Update** with the ensemble's ``y ~ N(μʸ, diag σʸ²)`` observed through ``C = [I 0]``. The observation is
  linear, so the unscented update from re-drawn sigma points (what filterpy does) equals the closed-form
  Kalman update exactly; the closed form is used because it is cheaper and needs no second Cholesky.

Everything is batched over leading dimensions and differentiable, so the GP's ELBO can back-propagate
through the filter into Q.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

from lvspc_core.config import FilterConfig
from lvspc_core.contracts.specs import TransitionModel
from lvspc_core.filtering.unscented import SigmaWeights, sigma_points, unscented_moments

Dynamics = Callable[[Tensor, Tensor], Tensor]


@dataclass(frozen=True)
class Belief:
    """Gaussian belief over z: ``mean[..., n]``, ``cov[..., n, n]``."""

    mean: Tensor
    cov: Tensor

    @property
    def std(self) -> Tensor:
        return torch.diagonal(self.cov, dim1=-2, dim2=-1).clamp_min(0).sqrt()


@dataclass(frozen=True)
class Propagation:
    """What one predict step computed: the sigma points, their images under the transition mean, the weights."""

    points: Tensor  # [..., 2n+1, n]
    images: Tensor  # [..., 2n+1, n]  f̂(χ, u) + μ_f(χ, u)
    weights: SigmaWeights
    noise: Tensor  # [..., n] the process noise added: diag Q(μᶻ, u) + floor


def _flat_eval(fn: Callable[[Tensor, Tensor], Tensor], z: Tensor, u: Tensor) -> Tensor:
    """Evaluate a ``(z[N, n], u[N, k]) → [N, n]`` model on broadcast leading dimensions."""
    lead = torch.broadcast_shapes(z.shape[:-1], u.shape[:-1])
    zf = z.expand(*lead, z.shape[-1]).reshape(-1, z.shape[-1])
    uf = u.expand(*lead, u.shape[-1]).reshape(-1, u.shape[-1])
    out = fn(zf, uf)
    return out.reshape(*lead, out.shape[-1])


class GPUKF:
    """Unscented Kalman filter over z with optional GP transition (``transition=None``: simple model only)."""

    def __init__(
        self,
        dynamics: Dynamics,
        observation_dim: int,
        cfg: FilterConfig,
        transition: TransitionModel | None = None,
        *,
        state_dim: int | None = None,
    ) -> None:
        self.dynamics = dynamics
        self.observation_dim = int(observation_dim)
        self.cfg = cfg
        self.transition = transition
        # n is needed only by initial_belief (predict/update read it from the belief).
        self.state_dim = state_dim if state_dim is not None else getattr(dynamics, "state_dim", None)
        self._weights: dict[tuple[int, torch.dtype, torch.device], SigmaWeights] = {}

    def weights(self, n: int, dtype: torch.dtype, device: torch.device) -> SigmaWeights:
        key = (n, dtype, device)
        if key not in self._weights:
            c = self.cfg
            self._weights[key] = SigmaWeights.merwe(n, c.alpha, c.beta, c.kappa, dtype, device)
        return self._weights[key]

    def initial_belief(self, mu_y: Tensor, var_y: Tensor, unobserved_std: float) -> Belief:
        """First belief: the observed part from the ensemble, the rest zero-mean with ``unobserved_std``."""
        n, m = self.state_dim, self.observation_dim
        if n is None:
            raise ValueError("GPUKF.initial_belief needs the state dimension: pass GPUKF(..., state_dim=n)")
        if mu_y.shape[-1] != m or var_y.shape[-1] != m:
            raise ValueError(f"mu_y and var_y must end in m={m}, got {tuple(mu_y.shape)}, {tuple(var_y.shape)}")
        lead = torch.broadcast_shapes(mu_y.shape[:-1], var_y.shape[:-1])
        rest = mu_y.new_zeros(*lead, n - m)
        mean = torch.cat([mu_y.expand(*lead, m), rest], dim=-1)
        var = torch.cat([var_y.expand(*lead, m), torch.full_like(rest, float(unobserved_std) ** 2)], dim=-1)
        return Belief(mean, torch.diag_embed(var))

    def process_noise(self, mean: Tensor, u: Tensor) -> Tensor:
        """``diag Q(μᶻ, u)`` plus the floor, ``[..., n]``."""
        floor = self.cfg.process_noise_floor
        if self.transition is None:
            lead = torch.broadcast_shapes(mean.shape[:-1], u.shape[:-1])
            return mean.new_full((*lead, mean.shape[-1]), floor)
        return _flat_eval(self.transition.variance, mean, u) + floor

    def transition_mean(self, z: Tensor, u: Tensor) -> Tensor:
        """``f̂_ρ(z, u) + μ_f(z, u)`` on broadcast leading dimensions."""
        nxt = self.dynamics(z, u)
        if self.transition is not None:
            nxt = nxt + _flat_eval(self.transition.mean_correction, z, u)
        return nxt

    def propagate(self, belief: Belief, u: Tensor) -> tuple[Belief, Propagation]:
        """Predict step that also returns the sigma points and their images (the GP's ELBO reuses them)."""
        n = belief.mean.shape[-1]
        w = self.weights(n, belief.mean.dtype, belief.mean.device)
        points = sigma_points(belief.mean, belief.cov, w)
        u_points = u.unsqueeze(-2).expand(*u.shape[:-1], points.shape[-2], u.shape[-1])
        images = self.transition_mean(points, u_points)
        mean, cov = unscented_moments(images, w)
        q = self.process_noise(belief.mean, u)
        cov = cov + torch.diag_embed(q.expand(*cov.shape[:-1]))
        return Belief(mean, cov), Propagation(points, images, w, q)

    def predict(self, belief: Belief, u: Tensor) -> Belief:
        return self.propagate(belief, u)[0]

    def update(self, belief: Belief, y: Tensor, var_y: Tensor) -> Belief:
        """Kalman update with ``y = C z + v``, ``v ~ N(0, diag var_y)``."""
        m = self.observation_dim
        P, mean = belief.cov, belief.mean
        p_zy = P[..., :, :m]  # [..., n, m]
        p_yy = P[..., :m, :m] + torch.diag_embed(var_y)
        chol = torch.linalg.cholesky(p_yy)
        gain_t = torch.cholesky_solve(p_zy.mT, chol)  # Kᵀ = S⁻¹ P_yz   [..., m, n]
        innovation = y - mean[..., :m]
        mean = mean + (gain_t.mT @ innovation.unsqueeze(-1)).squeeze(-1)
        cov = P - p_zy @ gain_t
        return Belief(mean, 0.5 * (cov + cov.mT))

    def step(self, belief: Belief, u_prev: Tensor, y: Tensor, var_y: Tensor) -> Belief:
        """Predict with the previous action, then update with the new observation."""
        return self.update(self.predict(belief, u_prev), y, var_y)
