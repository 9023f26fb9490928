"""The transition-uncertainty GP: where the simple model is wrong, and by how much.

The transition is ``z' ~ N(f̂_ρ(z, u) + μ_f(z, u), Q(z, u))`` (paper, Predicting Future Uncertainty). Each of
the n state dimensions has its own sparse variational GP (gpytorch, RBF kernel with ARD, whitened
inducing values ``γ ~ N(m, S)`` at learned pseudo-inputs ζ) on the input ``x = (z, u)``, normalised by the
data's mean and standard deviation. The GP's prior mean is zero on the *residual*, i.e. its mean function on
``z'`` is ``f̂_ρ``.

* ``Q(z, u)`` is the GP's latent predictive variance, used directly as the transition noise: this is the
  Parametric Predictive GP (Jankowiak, Pleiss & Gardner 2020), whose likelihood sees the predictive variance,
  so the GP learns state-dependent (aleatoric) noise.
* The full variant fixes ``m = 0`` (``mean_init_std=0`` and a frozen variational mean), so ``μ_f = 0``
  exactly: the GP may say *where* the simple model is unreliable but not bend its predictions. The
  ``gp-mean`` variant learns m.

**Training** (``fit``) maximises the paper's ELBO over the GP-UKF filtering distribution ``q(z_t)``, averaged
over reparameterised samples ``y = μʸ + σʸ ε`` of the ensemble's output:

    ELBO = Σ_t E_q(z_t)[log N(y_t | C z_t, diag σʸ²_t)] − KL(q(z_1) || N(0, I))
           − Σ_{t≥2} E_q(z_{t−1})[KL(q(z_t) || N(f̂(z_{t−1}, u) + μ_f, Q))]  − KL(q(γ) || p(γ)) · (1 / data)

The observation term is exact for a Gaussian q. The transition term's expectation over q(z_{t−1}) is taken
with the filter's own unscented transform: the sigma points' images give ``E[f] ≈ μ̄`` and
``Cov[f] ≈ Σ_f`` (weights Wᶜ), and ``E[(f − m_t)²] = diag Σ_f + (μ̄ − m_t)²``; Q is held at the prior mean,
exactly the Q the filter uses (evaluating Q at every sigma point would cost 2n + 1 times more GP work per
step for a correction that vanishes as q(z_{t−1}) narrows). Gradients flow through the filter into Q.

**The default objective is not this ELBO** (``GPConfig.objective = "marginal"``): it is the quantity the
ELBO bounds, the paper's ``log p(y_1:T | u_1:T)``, evaluated by the GP-UKF's innovations at the ensemble's
means, ``Σ_t log N(μʸ_t | C μ_t|t−1, C P_t|t−1 Cᵀ + diag σʸ²_t)`` (exact for a linear-Gaussian model).
Why: with q(z_t) the *filtering* distribution, the ELBO hardly constrains Q on unobserved states. A larger Q
there widens q(z_t) as much as the prior, so the KL term does not grow, while the filter follows the
observations more closely. Measured: on a double integrator with a true √Q_v = 0.05, the ELBO learns √Q_v =
0.28–0.45 (more with more iterations), the marginal objective 0.04–0.056. On tether data, the ELBO gives √Q =
0.63 m/s and 0.85 rad/s per step on the velocities, and mean normalised innovations of 0.05–0.13 (0.3–0.75
with Q at its floor; ~1 is consistent); the marginal objective, then averaged over samples of y, 0.07–0.09 and
0.17–0.40 (docs/results/tether.md). ``"elbo"`` keeps the paper's objective. The marginal is *not* averaged
over samples of y: see :meth:`TransitionGP._negative_marginal` for why that would make Q absorb the ensemble's
σʸ.

Trajectories are cut into windows of ``GPConfig.window`` steps (overlapping by one step, so every transition
is in some window); each Adam step uses ``GPConfig.batch_windows`` random windows, so one fit costs the same
whatever the size of D. Every window's filter starts from the ensemble's first output with
``unobserved_std`` on the unobserved states, as an episode does. Each fit starts afresh (new normalisation,
inducing points from a random subset of simple-model-filtered states, outputscale from the one-step
residuals): ρ changes between fits, so the old residual GP is not a good start.

Fitting runs in float64 whatever the run's dtype (the filter's and S's Cholesky factors are fragile in
float32; gpytorch factorises K_ZZ in float64 too). **Prediction** in MPPI uses a cache built once per fit (:class:`PosteriorTerms`): per output the
inducing points over the lengthscales, the prior variance, and ``s² L⁻ᵀ(S − I)L⁻¹`` with ``L = chol(K_ZZ)``,
so ``var(x) = k(x, x) + e(x)ᵀ M e(x)`` needs only the kernel features ``e(x)`` and one ``[N, M] × [M, M]``
product per output, diagonal only, in the caller's dtype. The ``lowrank`` path keeps the r largest-|λ|
eigen-directions of ``S − I`` in the whitened basis (``M ≈ V Λ Vᵀ`` with ``V = L⁻ᵀ U_r``): because
``‖L⁻¹k_Zx‖² ≤ k(x, x)``, its absolute error is at most ``(s + jitter) · max |λ_dropped|``
(:meth:`TransitionGP.lowrank_error_bound`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import gpytorch
import torch
from torch import Tensor

from lvspc_core.config import FilterConfig, GPConfig
from lvspc_core.contracts.specs import TransitionModel
from lvspc_core.devices import intra_op_threads
from lvspc_core.filtering.gpukf import GPUKF, Belief
from lvspc_core.trajectory import Trajectory

_FIT_DTYPE = torch.float64
#: Rows of the flat input evaluated at once by the cached path: bounds the [n, chunk, M] feature block.
_CHUNK = 4096


@dataclass(frozen=True)
class PosteriorTerms:
    """One fitted posterior in the form its diagonal predictive needs; leading dimension = output (n)."""

    z_scaled: Tensor  # [n, M, d] inducing points / lengthscale, in normalised input space
    inv_lengthscale: Tensor  # [n, d]
    prior_var: Tensor  # [n] k(x, x) + jitter (gpytorch adds its Cholesky jitter to the predictive diagonal)
    middle: Tensor  # [n, M, M] s² L⁻ᵀ (S − I) L⁻¹
    mean_weights: Tensor | None  # [n, M] s L⁻ᵀ m; None for the zero-mean variant
    min_variance: float

    def to(self, dtype: torch.dtype, device: torch.device) -> PosteriorTerms:
        mw = None if self.mean_weights is None else self.mean_weights.to(device, dtype)
        return PosteriorTerms(
            self.z_scaled.to(device, dtype),
            self.inv_lengthscale.to(device, dtype),
            self.prior_var.to(device, dtype),
            self.middle.to(device, dtype),
            mw,
            self.min_variance,
        )

    def select(self, outputs: Sequence[int]) -> PosteriorTerms:
        """The terms of the given outputs only, in that order."""
        index = list(outputs)
        mw = None if self.mean_weights is None else self.mean_weights[index]
        return PosteriorTerms(
            self.z_scaled[index], self.inv_lengthscale[index], self.prior_var[index], self.middle[index], mw, self.min_variance
        )


@dataclass(frozen=True)
class LowRankTerms:
    """``M ≈ Σ_r λ_r v_r v_rᵀ`` per output, directions sorted by decreasing ``|λ|`` (slice for any rank)."""

    factor: Tensor  # [n, M, M] columns s L⁻ᵀ u_r
    eigenvalues: Tensor  # [n, M] eigenvalues of S − I, sorted by decreasing |λ|


class _SVGP(gpytorch.models.ApproximateGP):
    """n independent SVGPs (batch dimension = output), RBF-ARD kernels, zero prior mean on the residual."""

    def __init__(self, outputs: int, inducing: Tensor, free_mean: bool) -> None:
        m = inducing.shape[-2]
        dist = gpytorch.variational.CholeskyVariationalDistribution(
            m, batch_shape=torch.Size([outputs]), mean_init_std=0.0
        )
        base = gpytorch.variational.VariationalStrategy(self, inducing, dist, learn_inducing_locations=True)
        strategy = gpytorch.variational.IndependentMultitaskVariationalStrategy(base, num_tasks=outputs)
        super().__init__(strategy)
        d = inducing.shape[-1]
        self.mean_module = gpytorch.means.ZeroMean(batch_shape=torch.Size([outputs]))
        self.covar_module = gpytorch.kernels.ScaleKernel(
            gpytorch.kernels.RBFKernel(ard_num_dims=d, batch_shape=torch.Size([outputs])),
            batch_shape=torch.Size([outputs]),
        )
        # The distribution is already at its prior (m = 0, S = I); without this flag gpytorch would re-initialise
        # it (m, S overwritten) on the first call, e.g. the first reference prediction after a fit.
        base.variational_params_initialized.fill_(1)
        if not free_mean:
            dist.variational_mean.requires_grad_(False)

    def forward(self, x: Tensor) -> gpytorch.distributions.MultivariateNormal:
        return gpytorch.distributions.MultivariateNormal(self.mean_module(x), self.covar_module(x))

    @property
    def base_strategy(self) -> gpytorch.variational.VariationalStrategy:
        return self.variational_strategy.base_variational_strategy


@dataclass(frozen=True)
class _Factors:
    """The pieces both the predictive and its low-rank form are built from (float64, per output)."""

    z_scaled: Tensor  # [n, M, d]
    inv_lengthscale: Tensor  # [n, d]
    outputscale: Tensor  # [n]
    jitter: float
    l_inv: Tensor  # [n, M, M] L⁻¹, L = chol(K_ZZ + jitter I)
    s_minus_i: Tensor  # [n, M, M] whitened S − I
    mean: Tensor  # [n, M] whitened m


def _factors(model: _SVGP) -> _Factors:
    """Factorise the model's current posterior the way gpytorch's VariationalStrategy does (differentiable)."""
    base = model.base_strategy
    jitter = float(base.jitter_val)
    kernel = model.covar_module
    inv_ls = 1.0 / kernel.base_kernel.lengthscale.squeeze(-2)
    s = kernel.outputscale
    z_scaled = base.inducing_points * inv_ls.unsqueeze(-2)
    eye = torch.eye(z_scaled.shape[-2], dtype=z_scaled.dtype, device=z_scaled.device)
    kzz = s[:, None, None] * torch.exp(-0.5 * _sqdist(z_scaled, z_scaled))
    chol = torch.linalg.cholesky(kzz + jitter * eye)
    l_inv = torch.linalg.solve_triangular(chol, eye.expand_as(chol), upper=False)
    q = base._variational_distribution()  # not .variational_distribution: gpytorch memoises that property
    return _Factors(z_scaled, inv_ls, s, jitter, l_inv, q.lazy_covariance_matrix.to_dense() - eye, q.mean)


def posterior_terms(model: _SVGP, free_mean: bool) -> PosteriorTerms:
    """The model's current posterior as :class:`PosteriorTerms` (differentiable)."""
    f = _factors(model)
    middle = f.l_inv.mT @ f.s_minus_i @ f.l_inv
    middle = (f.outputscale**2)[:, None, None] * 0.5 * (middle + middle.mT)
    mean_weights = None
    if free_mean:
        mean_weights = f.outputscale[:, None] * (f.l_inv.mT @ f.mean.unsqueeze(-1)).squeeze(-1)
    return PosteriorTerms(
        f.z_scaled,
        f.inv_lengthscale,
        f.outputscale + f.jitter,
        middle,
        mean_weights,
        gpytorch.settings.min_variance.value(f.z_scaled.dtype),
    )


def inducing_kl(model: _SVGP) -> Tensor:
    """KL(q(γ) || p(γ)) per output in the whitened parameterisation, ``KL(N(m, S) || N(0, I))``.

    Written out rather than taken from ``kl_divergence()``, which gpytorch memoises until the strategy is
    next called: training never calls it (the predictive comes from :func:`posterior_terms`).
    """
    dist = model.base_strategy._variational_distribution
    chol = dist.chol_variational_covar.tril()
    mean = dist.variational_mean
    size = chol.shape[-1]
    trace = chol.square().sum((-2, -1))
    logdet = 2.0 * chol.diagonal(dim1=-2, dim2=-1).abs().log().sum(-1)
    return 0.5 * (trace + mean.square().sum(-1) - size - logdet)


def _sqdist(a: Tensor, b: Tensor) -> Tensor:
    """Squared distances ``[..., A, B]`` between rows of ``a[..., A, d]`` and ``b[..., B, d]``."""
    return (a.unsqueeze(-2) - b.unsqueeze(-3)).square().sum(-1)


def kernel_features(x: Tensor, terms: PosteriorTerms) -> Tensor:
    """``e(x) = exp(−½‖(x − ζ)/ℓ‖²)`` for normalised ``x[N, d]`` → ``[n, N, M]`` (outputscale folded elsewhere).

    One batched matmul on augmented vectors ``[x/ℓ, −½‖x/ℓ‖², 1] · [ζ/ℓ, 1, −½‖ζ/ℓ‖²]`` gives the exponent
    directly, then one in-place exp: no ``[n, N, M, d]`` difference tensor.
    """
    xs = x.unsqueeze(0) * terms.inv_lengthscale.unsqueeze(-2)  # [n, N, d]
    one_x = torch.ones_like(xs[..., :1])
    one_z = torch.ones_like(terms.z_scaled[..., :1])
    xa = torch.cat([xs, -0.5 * xs.square().sum(-1, keepdim=True), one_x], dim=-1)
    za = torch.cat([terms.z_scaled, one_z, -0.5 * terms.z_scaled.square().sum(-1, keepdim=True)], dim=-1)
    exponent = xa @ za.mT
    return exponent.clamp_max_(0.0).exp_() if not exponent.requires_grad else exponent.clamp_max(0.0).exp()


def exact_variance(x: Tensor, terms: PosteriorTerms) -> Tensor:
    """Diagonal predictive variance ``[N, n]`` of normalised inputs ``x[N, d]``."""
    feats = kernel_features(x, terms)
    quad = ((feats @ terms.middle) * feats).sum(-1)
    return (terms.prior_var.unsqueeze(-1) + quad).mT.clamp_min(terms.min_variance)


def lowrank_variance(x: Tensor, terms: PosteriorTerms, lowrank: LowRankTerms, rank: int) -> Tensor:
    """:func:`exact_variance` with ``M`` replaced by its top-``rank`` whitened eigen-directions."""
    feats = kernel_features(x, terms)
    proj = feats @ lowrank.factor[..., :rank]  # [n, N, r]
    quad = proj.square() @ lowrank.eigenvalues[..., :rank].unsqueeze(-1)
    return (terms.prior_var.unsqueeze(-1) + quad.squeeze(-1)).mT.clamp_min(terms.min_variance)


def mean_correction_of(x: Tensor, terms: PosteriorTerms) -> Tensor:
    """Posterior mean ``[N, n]`` of the residual (zeros for the zero-mean variant)."""
    if terms.mean_weights is None:
        return x.new_zeros(x.shape[0], terms.prior_var.shape[0])
    return (kernel_features(x, terms) @ terms.mean_weights.unsqueeze(-1)).squeeze(-1).mT


@dataclass(frozen=True)
class _Windows:
    """Trajectories cut into fixed-length windows, padded; ``mask[b, t]`` marks real steps."""

    mu_y: Tensor  # [B, W, m]
    var_y: Tensor  # [B, W, m]
    u: Tensor  # [B, W, k]
    mask: Tensor  # [B, W] bool, a prefix of each row

    @classmethod
    def cut(cls, trajectories: list[Trajectory], window: int, device: torch.device) -> _Windows:
        mus, vars_, us, masks = [], [], [], []
        for traj in trajectories:
            length = len(traj)
            if length < 2:
                continue
            start = 0
            while True:
                stop = min(start + window, length)
                pad = window - (stop - start)
                mu = torch.as_tensor(traj.mu_y[start:stop], dtype=_FIT_DTYPE)
                var = torch.as_tensor(traj.var_y[start:stop], dtype=_FIT_DTYPE)
                u = torch.as_tensor(traj.u[start:stop], dtype=_FIT_DTYPE)
                mus.append(torch.cat([mu, mu[-1:].expand(pad, -1)]))
                vars_.append(torch.cat([var, var[-1:].expand(pad, -1)]))
                us.append(torch.cat([u, torch.zeros(pad, u.shape[1], dtype=_FIT_DTYPE)]))
                masks.append(torch.arange(window) < stop - start)
                if stop >= length:
                    break
                start = stop - 1  # overlap one step: the transition across the cut stays in the data
        if not mus:
            raise ValueError("TransitionGP.fit needs at least one trajectory with two or more steps")
        return cls(*(torch.stack(t).to(device) for t in (mus, vars_, us, masks)))

    def take(self, index: Tensor) -> _Windows:
        return _Windows(self.mu_y[index], self.var_y[index], self.u[index], self.mask[index])

    @property
    def transitions(self) -> int:
        return int((self.mask[:, 1:]).sum())


class _LiveTransition:
    """The GP's current (differentiable) posterior, as the filter sees it during training."""

    def __init__(self, gp: TransitionGP, terms: PosteriorTerms) -> None:
        self.gp, self.terms = gp, terms

    def mean_correction(self, z: Tensor, u: Tensor) -> Tensor:
        return mean_correction_of(self.gp.normalise(z, u), self.terms)

    def variance(self, z: Tensor, u: Tensor, outputs: Sequence[int] | None = None) -> Tensor:
        terms = self.terms if outputs is None else self.terms.select(outputs)
        return exact_variance(self.gp.normalise(z, u), terms)


def _gaussian_kl_to_standard(belief: Belief) -> Tensor:
    """KL(N(m, P) || N(0, I)) per batch element."""
    n = belief.mean.shape[-1]
    logdet = 2.0 * torch.linalg.cholesky(belief.cov).diagonal(dim1=-2, dim2=-1).log().sum(-1)
    trace = belief.cov.diagonal(dim1=-2, dim2=-1).sum(-1)
    return 0.5 * (trace + belief.mean.square().sum(-1) - n - logdet)


class TransitionGP(torch.nn.Module, TransitionModel):
    """The learned transition correction (gpytorch SVGPs) with the cached fast predictive variance."""

    def __init__(self, n: int, k: int, cfg: GPConfig, free_mean: bool, device: torch.device, dtype: torch.dtype):
        super().__init__()
        self.n, self.k, self.cfg, self.free_mean = n, k, cfg, free_mean
        self.dtype = dtype
        d = n + k
        # Shapes are fixed by (n, k, cfg); values are set by fit() or load_state_dict().
        inducing = torch.zeros(n, cfg.inducing_points, d, dtype=_FIT_DTYPE)
        self.svgp = _SVGP(n, inducing, free_mean).to(device=device, dtype=_FIT_DTYPE)
        self.register_buffer("input_shift", torch.zeros(d, dtype=_FIT_DTYPE, device=device))
        self.register_buffer("input_scale", torch.ones(d, dtype=_FIT_DTYPE, device=device))
        self.register_buffer("fitted", torch.tensor(False, device=device))
        self._terms: PosteriorTerms | None = None
        self._lowrank: LowRankTerms | None = None
        # Per (dtype, device, outputs): the fitted terms converted and sliced once per fit, not once per command.
        self._prediction_cache: dict[
            tuple[torch.dtype, torch.device, tuple[int, ...] | None], tuple[PosteriorTerms, LowRankTerms]
        ] = {}

    @classmethod
    def create(
        cls, n: int, k: int, cfg: GPConfig, free_mean: bool, device: torch.device | str, dtype: torch.dtype
    ) -> TransitionGP:
        return cls(n, k, cfg, free_mean, torch.device(device), dtype)

    @property
    def device(self) -> torch.device:
        return self.input_shift.device

    # ------------------------------------------------------------------------------------ prediction
    def normalise(self, z: Tensor, u: Tensor) -> Tensor:
        """GP input ``(z, u)`` → normalised ``[N, n + k]`` in z's dtype."""
        x = torch.cat([z, u.to(z.dtype)], dim=-1)
        return (x - self.input_shift.to(z.dtype)) / self.input_scale.to(z.dtype)

    def _cached(
        self, dtype: torch.dtype, device: torch.device, outputs: Sequence[int] | None = None
    ) -> tuple[PosteriorTerms, LowRankTerms]:
        if self._terms is None or self._lowrank is None:
            raise RuntimeError("TransitionGP: fit() or load_state_dict() a fitted state before predicting")
        selected = None if outputs is None else tuple(int(i) for i in outputs)
        key = (dtype, device, selected)
        if key not in self._prediction_cache:
            terms, factor, eig = self._terms, self._lowrank.factor, self._lowrank.eigenvalues
            if selected is not None:
                index = list(selected)
                terms, factor, eig = terms.select(index), factor[index], eig[index]
            self._prediction_cache[key] = (terms.to(dtype, device), LowRankTerms(factor.to(device, dtype), eig.to(device, dtype)))
        return self._prediction_cache[key]

    def _chunked(self, fn: Callable[[Tensor], Tensor], z: Tensor, u: Tensor) -> Tensor:
        with torch.no_grad():
            x = self.normalise(z, u)
            if x.shape[0] <= _CHUNK:
                return fn(x)
            return torch.cat([fn(part) for part in x.split(_CHUNK)])

    def variance(self, z: Tensor, u: Tensor, outputs: Sequence[int] | None = None) -> Tensor:
        """diag Q ``[N, n]`` (``[N, len(outputs)]`` with ``outputs``) by the path ``GPConfig.fast_variance`` selects."""
        if self.cfg.fast_variance == "lowrank":
            return self.variance_lowrank(z, u, self.cfg.lowrank_rank, outputs)
        return self.variance_exact(z, u, outputs)

    def variance_exact(self, z: Tensor, u: Tensor, outputs: Sequence[int] | None = None) -> Tensor:
        terms, _ = self._cached(z.dtype, z.device, outputs)
        return self._chunked(lambda x: exact_variance(x, terms), z, u)

    def variance_lowrank(self, z: Tensor, u: Tensor, rank: int, outputs: Sequence[int] | None = None) -> Tensor:
        terms, lowrank = self._cached(z.dtype, z.device, outputs)
        rank = min(rank, lowrank.eigenvalues.shape[-1])
        return self._chunked(lambda x: lowrank_variance(x, terms, lowrank, rank), z, u)

    def prior_variance(self) -> Tensor:
        """Per output, the GP's prior variance ``[n]`` (outputscale + jitter): the σᶻ² of a state far from the data,
        the unit in which a normalised σᶻ compares entries of different units."""
        if self._terms is None:
            raise RuntimeError("TransitionGP: not fitted")
        return self._terms.prior_var.clone()

    def lowrank_error_bound(self, rank: int) -> Tensor:
        """Per output, the bound ``(s + jitter) · max |λ_dropped|`` on the low-rank path's absolute error."""
        if self._terms is None or self._lowrank is None:
            raise RuntimeError("TransitionGP: not fitted")
        eig = self._lowrank.eigenvalues
        dropped = eig[:, rank:].abs().amax(-1) if rank < eig.shape[-1] else torch.zeros_like(eig[:, 0])
        return self._terms.prior_var * dropped

    def mean_correction(self, z: Tensor, u: Tensor) -> Tensor:
        """μ_f ``[N, n]``: exactly zero for the full variant."""
        if not self.free_mean:
            return z.new_zeros(*z.shape[:-1], self.n)
        terms, _ = self._cached(z.dtype, z.device)
        return self._chunked(lambda x: mean_correction_of(x, terms), z, u)

    def _gpytorch_predictive(self, z: Tensor, u: Tensor) -> gpytorch.distributions.MultitaskMultivariateNormal:
        self.svgp.eval()
        x = self.normalise(z.to(_FIT_DTYPE), u.to(_FIT_DTYPE))
        return self.svgp(x)

    def gpytorch_variance(self, z: Tensor, u: Tensor) -> Tensor:
        """The reference path: gpytorch's own predictive variance ``[N, n]`` (slow; tests and benchmarks)."""
        with torch.no_grad():
            return self._gpytorch_predictive(z, u).variance.to(z.dtype)

    def gpytorch_mean(self, z: Tensor, u: Tensor) -> Tensor:
        """gpytorch's predictive mean of the residual ``[N, n]`` (reference for :meth:`mean_correction`)."""
        with torch.no_grad():
            return self._gpytorch_predictive(z, u).mean.to(z.dtype)

    def _refresh_cache(self) -> None:
        """Rebuild the per-fit prediction cache from the current parameters (after fit / load)."""
        self._prediction_cache.clear()
        if not bool(self.fitted):
            self._terms = self._lowrank = None
            return
        with torch.no_grad():
            terms = posterior_terms(self.svgp, self.free_mean)
            f = _factors(self.svgp)
            eig, vecs = torch.linalg.eigh(0.5 * (f.s_minus_i + f.s_minus_i.mT))
            order = eig.abs().argsort(dim=-1, descending=True)
            eig = eig.gather(-1, order)
            vecs = vecs.gather(-1, order.unsqueeze(-2).expand_as(vecs))
            factor = f.outputscale[:, None, None] * (f.l_inv.mT @ vecs)
        self._terms = terms
        self._lowrank = LowRankTerms(factor, eig)

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False) -> Any:
        result = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self.svgp.eval()  # as fit() leaves it: a restored GP is one to predict with
        self._refresh_cache()
        return result

    # ------------------------------------------------------------------------------------ training
    def _initialise(self, inputs: Tensor, residuals: Tensor, generator: torch.Generator) -> None:
        """Normalisation, inducing points (random subset of the inputs), outputscale (residual variance)."""
        shift = inputs.mean(0)
        scale = inputs.std(0).clamp_min(1e-6) if inputs.shape[0] > 1 else torch.ones_like(shift)
        self.input_shift.copy_(shift)
        self.input_scale.copy_(scale)
        x = (inputs - shift) / scale
        count = self.cfg.inducing_points
        order = torch.randperm(x.shape[0], generator=generator)
        if x.shape[0] >= count:
            z = x[order[:count].to(x.device)]
        else:  # fewer states than inducing points: repeat them, slightly perturbed so K_ZZ stays regular
            extra = torch.randint(x.shape[0], (count - x.shape[0],), generator=generator)
            noise = 0.05 * torch.randn(count - x.shape[0], x.shape[1], generator=generator, dtype=_FIT_DTYPE)
            z = torch.cat([x, x[extra.to(x.device)] + noise.to(x.device)])
        fresh = _SVGP(self.n, z.unsqueeze(0).expand(self.n, -1, -1).clone(), self.free_mean)
        fresh = fresh.to(device=self.device, dtype=_FIT_DTYPE)
        fresh.covar_module.outputscale = residuals.square().mean(0).clamp_min(1e-6)
        fresh.covar_module.base_kernel.lengthscale = torch.ones_like(fresh.covar_module.base_kernel.lengthscale)
        self.svgp = fresh

    def _simple_filter(self, kf: GPUKF, data: _Windows, unobserved_std: float) -> Tensor:
        """Filtered means ``[B, W, n]`` with the simple model only and y = μʸ (to initialise the GP)."""
        belief = kf.initial_belief(data.mu_y[:, 0], data.var_y[:, 0], unobserved_std)
        means = [belief.mean]
        for t in range(1, data.mu_y.shape[1]):
            belief = kf.step(belief, data.u[:, t - 1], data.mu_y[:, t], data.var_y[:, t])
            means.append(belief.mean)
        return torch.stack(means, dim=1)

    def _filter_inputs(
        self, kf: GPUKF, batch: _Windows, eps: Tensor | None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Point the filter at the current posterior; y, σʸ², u and mask as ``[S, B, W, ·]``.

        ``y = μʸ + σʸ ε`` for samples ``eps[S, B, W, m]``, or ``y = μʸ`` (S = 1) for ``eps=None``.
        """
        kf.transition = _LiveTransition(self, posterior_terms(self.svgp, self.free_mean))
        y = batch.mu_y.unsqueeze(0) if eps is None else batch.mu_y + batch.var_y.sqrt() * eps
        var_y = batch.var_y.expand_as(y)
        u = batch.u.expand(y.shape[0], *batch.u.shape)
        mask = batch.mask.to(_FIT_DTYPE).expand(y.shape[:-1])
        return y, var_y, u, mask

    def _negative_elbo(
        self, kf: GPUKF, batch: _Windows, eps: Tensor, unobserved_std: float, data_size: int
    ) -> Tensor:
        """−ELBO per data point for one minibatch of windows and reparameterised samples ``eps[S, B, W, m]``."""
        y, var_y, u, mask = self._filter_inputs(kf, batch, eps)
        m = kf.observation_dim
        belief = kf.initial_belief(y[..., 0, :], var_y[..., 0, :], unobserved_std)
        total = -_gaussian_kl_to_standard(belief) * mask[..., 0]
        for t in range(y.shape[-2]):
            if t > 0:
                pred, prop = kf.propagate(belief, u[..., t - 1, :])
                belief = kf.update(pred, y[..., t, :], var_y[..., t, :])
                q = prop.noise
                spread = pred.cov.diagonal(dim1=-2, dim2=-1) - q  # diag Σ_f of the images
                miss = (pred.mean - belief.mean).square()
                p_diag = belief.cov.diagonal(dim1=-2, dim2=-1)
                logdet = 2.0 * torch.linalg.cholesky(belief.cov).diagonal(dim1=-2, dim2=-1).log().sum(-1)
                kl = 0.5 * (((p_diag + spread + miss) / q + q.log()).sum(-1) - belief.mean.shape[-1] - logdet)
                total = total - kl * mask[..., t]
            r = var_y[..., t, :]
            p_obs = belief.cov.diagonal(dim1=-2, dim2=-1)[..., :m]
            resid = (y[..., t, :] - belief.mean[..., :m]).square()
            loglik = -0.5 * (torch.log(2 * math.pi * r) + (resid + p_obs) / r).sum(-1)
            total = total + loglik * mask[..., t]
        steps = mask.sum()
        kl_gamma = inducing_kl(self.svgp).sum()
        return -(total.sum() / steps) + kl_gamma / data_size

    def _negative_marginal(self, kf: GPUKF, batch: _Windows, unobserved_std: float, data_size: int) -> Tensor:
        """−log p(y_2:W | y_1, u) per data point, by the filter's innovations at ``y = μʸ``.

        ``log p(y_t | y_<t) = log N(μʸ_t | C μ_t|t−1, C P_t|t−1 Cᵀ + diag σʸ²_t)``: exact for a linear-Gaussian
        model, the UKF's approximation otherwise. Unlike the filtering ELBO, too large a Q costs here: it
        widens every later innovation's covariance, also through unobserved states that feed the observed ones.

        The ensemble's N(μʸ, σʸ²) is already in the likelihood, as observation noise, so y is not sampled.
        Averaging over samples ``y = μʸ + σʸ ε`` would give ``log N(μʸ | m, S) − ½ tr(S⁻¹ diag σʸ²)``, counting
        σʸ² twice. Per dimension its optimum is ``C P Cᵀ = (μʸ − C μ)²``, the whole innovation power, where the
        exact one is its excess over σʸ²: the sampled objective puts into Q what σʸ already explains.
        Measured with σʸ = σ of the true observation noise and a true √Q = (0, 0.05) on a double integrator
        (100 Adam steps): sampled, √Q_p ≈ σʸ (0.011 / 0.032 / 0.052 for σʸ = 0.01 / 0.03 / 0.05) and
        √Q_v 0.049 / 0.075 / 0.097; at μʸ, √Q_p 0.007 / 0.014 / 0.022 and √Q_v 0.047 / 0.071 / 0.090.
        """
        y, var_y, u, mask = self._filter_inputs(kf, batch, None)
        m = kf.observation_dim
        belief = kf.initial_belief(y[..., 0, :], var_y[..., 0, :], unobserved_std)
        total = y.new_zeros(y.shape[:-2])
        for t in range(1, y.shape[-2]):
            pred = kf.predict(belief, u[..., t - 1, :])
            s = pred.cov[..., :m, :m] + torch.diag_embed(var_y[..., t, :])
            chol = torch.linalg.cholesky(s)
            white = torch.linalg.solve_triangular(
                chol, (y[..., t, :] - pred.mean[..., :m]).unsqueeze(-1), upper=False
            ).squeeze(-1)
            logdet = 2.0 * chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)
            loglik = -0.5 * (white.square().sum(-1) + logdet + m * math.log(2 * math.pi))
            total = total + loglik * mask[..., t]
            belief = kf.update(pred, y[..., t, :], var_y[..., t, :])
        steps = mask[..., 1:].sum().clamp_min(1.0)
        kl_gamma = inducing_kl(self.svgp).sum()
        return -(total.sum() / steps) + kl_gamma / data_size

    def fit(
        self,
        trajectories: list[Trajectory],
        dynamics: Callable[[Tensor, Tensor], Tensor],
        filter_cfg: FilterConfig,
        unobserved_std: float,
        generator: torch.Generator,
        progress: bool = False,
    ) -> dict[str, Any]:
        """Fit on all episodes so far (see the module docstring); returns the loss curve and timings.

        Runs with ``GPConfig.fit_threads`` torch threads: the fit is thousands of small ops, for which a second
        intra-op thread only adds synchronisation (docs/performance.md).
        """
        with intra_op_threads(self.cfg.fit_threads):
            return self._fit(trajectories, dynamics, filter_cfg, unobserved_std, generator, progress)

    def _fit(
        self,
        trajectories: list[Trajectory],
        dynamics: Callable[[Tensor, Tensor], Tensor],
        filter_cfg: FilterConfig,
        unobserved_std: float,
        generator: torch.Generator,
        progress: bool,
    ) -> dict[str, Any]:
        started = time.perf_counter()
        cfg = self.cfg
        data = _Windows.cut(trajectories, cfg.window, self.device)
        m = data.mu_y.shape[-1]

        def dyn64(z: Tensor, u: Tensor) -> Tensor:
            return dynamics(z, u).to(_FIT_DTYPE)

        kf = GPUKF(dyn64, m, filter_cfg, None, state_dim=self.n)
        with torch.no_grad():
            means = self._simple_filter(kf, data, unobserved_std)
            valid = data.mask[:, 1:]
            z0, u0, z1 = means[:, :-1][valid], data.u[:, :-1][valid], means[:, 1:][valid]
            residuals = z1 - dyn64(z0, u0)
        self.fitted.fill_(False)
        self._refresh_cache()
        self._initialise(torch.cat([z0, u0], dim=-1), residuals, generator)
        params = [p for p in self.svgp.parameters() if p.requires_grad]
        optimiser = torch.optim.Adam(params, lr=cfg.lr)
        batch = min(cfg.batch_windows, data.mask.shape[0])
        data_size = max(1, int(data.mask.sum()))
        losses: list[float] = []
        self.svgp.train()
        steps = range(cfg.iterations)
        if progress:
            from tqdm import tqdm

            steps = tqdm(steps, desc="GP fit", leave=False)
        for _ in steps:
            index = torch.randperm(data.mask.shape[0], generator=generator)[:batch].to(self.device)
            chosen = data.take(index)
            optimiser.zero_grad(set_to_none=True)
            if cfg.objective == "marginal":
                loss = self._negative_marginal(kf, chosen, unobserved_std, data_size)
            else:
                shape = (cfg.observation_samples, *chosen.mu_y.shape)
                eps = torch.randn(shape, generator=generator, dtype=_FIT_DTYPE).to(self.device)
                loss = self._negative_elbo(kf, chosen, eps, unobserved_std, data_size)
            loss.backward()
            optimiser.step()
            losses.append(float(loss.detach()))
        kf.transition = None
        self.svgp.eval()
        self.fitted.fill_(True)
        self._refresh_cache()
        return {
            "loss_initial": losses[0] if losses else float("nan"),
            "loss_final": losses[-1] if losses else float("nan"),
            "loss_curve": losses,
            "iterations": len(losses),
            "windows": int(data.mask.shape[0]),
            "transitions": data.transitions,
            "time_s": time.perf_counter() - started,
        }
