"""The scaled unscented transform (Wan & van der Merwe, 2000), batched in torch.

Convention (the same as filterpy's ``MerweScaledSigmaPoints(n, alpha, beta, kappa)``):

* ``λ = α²(n + κ) − n``; with ``A`` the lower Cholesky factor of ``(n + λ) Σ``, the ``2n + 1`` points are
  ``χ₀ = μ``, ``χᵢ = μ + A[:, i−1]`` and ``χₙ₊ᵢ = μ − A[:, i−1]`` for ``i = 1..n``;
* mean weights ``W₀ᵐ = λ / (n + λ)``, covariance weight ``W₀ᶜ = W₀ᵐ + 1 − α² + β``, all others
  ``1 / (2(n + λ))``.

α sets the spread (small α keeps the points close to the mean), β encodes prior knowledge of the
distribution (2 is optimal for a Gaussian), κ is a secondary scaling. With ``α = 1, κ = 0`` (the defaults in
:class:`~lvspc_core.config.FilterConfig`) λ = 0: the points lie at ``μ ± √n`` standard deviations, the centre
has mean weight 0 and the rule is the spherical cubature rule, exact for quadratic functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass(frozen=True)
class SigmaWeights:
    """Weights of the ``2n + 1`` scaled sigma points, and the scale ``n + λ`` of the covariance root."""

    mean: Tensor  # [2n+1]
    cov: Tensor  # [2n+1]
    scale: float  # n + λ

    @classmethod
    def merwe(
        cls, n: int, alpha: float, beta: float, kappa: float, dtype: torch.dtype, device: torch.device | str
    ) -> SigmaWeights:
        lam = alpha**2 * (n + kappa) - n
        scale = n + lam
        if scale <= 0:
            raise ValueError(f"n + λ = {scale} must be positive (n={n}, alpha={alpha}, kappa={kappa})")
        wm = torch.full((2 * n + 1,), 0.5 / scale, dtype=dtype, device=device)
        wc = wm.clone()
        wm[0] = lam / scale
        wc[0] = lam / scale + (1.0 - alpha**2 + beta)
        return cls(wm, wc, scale)


def sigma_points(mean: Tensor, cov: Tensor, weights: SigmaWeights) -> Tensor:
    """``[..., n]``, ``[..., n, n]`` → the sigma points ``[..., 2n+1, n]`` in the order documented above."""
    root = torch.linalg.cholesky(cov * weights.scale)  # [..., n, n]; columns are the offsets
    offsets = root.mT  # [..., n(point), n(coord)]
    centre = mean.unsqueeze(-2)
    return torch.cat([centre, centre + offsets, centre - offsets], dim=-2)


def unscented_moments(points: Tensor, weights: SigmaWeights) -> tuple[Tensor, Tensor]:
    """Weighted mean ``[..., d]`` and covariance ``[..., d, d]`` of transformed sigma points ``[..., 2n+1, d]``."""
    mean = torch.einsum("p,...pd->...d", weights.mean, points)
    dev = points - mean.unsqueeze(-2)
    cov = torch.einsum("p,...pd,...pe->...de", weights.cov, dev, dev)
    return mean, 0.5 * (cov + cov.mT)
