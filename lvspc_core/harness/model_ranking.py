"""Which simple model explains a complex env best: ``lvspc select`` (the paper's open question, answered by data).

The paper controls each complex system with one hand-picked simple model and leaves "a way to decide which is
most appropriate" to future work. Here every installed simple model that has a renderer and a cost for the env
is scored on one short log of the env (uniformly random actions within the env's bounds, a fixed seed, a budget
of ``steps`` env steps; no task success needed), through the same perception ensemble ``lvspc run`` would use
(:func:`lvspc_core.harness.runner.ensure_perception`: the cache, or a given ``perception_checkpoint``).

Three measures per model, each computed on the same frames:

``sigma_ratio`` (visual similarity, the paper's own measure)
    the mean over the log's frames and the m observed entries of σʸ_j / s_j, where s_j is the std of label j in
    the ensemble's training data (its normaliser): 0 means certain, about 1 means the ensemble knows no more
    about y than the spread of its training labels. Unit-free, so models with different y compare.
``log_likelihood`` (dynamics fidelity)
    ρ̂ is identified on the log by :func:`lvspc_core.learning.sysid.identify` (the run's ``sysid`` settings,
    from the nominal ρ). Then the GP-UKF without a GP (simple model at ρ̂, ``filter.process_noise_floor`` as Q)
    filters each log episode, fed the ensemble mean μʸ_t with σʸ_t² as the observation noise, starting from
    the ensemble's first output. For every transition t → t+1 the filtered belief N(μᶻ_t, Σᶻ_t) is propagated
    with u_t to N(μ⁻, Σ⁻), and the score is log N(μʸ_{t+1}; C μ⁻, C Σ⁻ Cᵀ + diag σʸ_{t+1}²): the probability the
    model gave, one step ahead, to what perception saw next. It is averaged over transitions and divided by m,
    with y in units of s (so: + Σ_j log s_j before dividing): nats per observed entry, comparable across models.
``in_regime_fraction``
    the share of the env's test tasks whose first frame (reset with the evaluation seed) has mean σʸ at or
    below the model's ``sysid.uncertainty_threshold`` α: the starts where LVSPC would trust the model.

Ranking rule (fixed before any validation; docs/select.md): models in regime on at least half of the test
starts come first; within each group the higher ``log_likelihood`` ranks higher; likelihoods equal when
rounded to 1e-9 nats go to the lower ``sigma_ratio``. The gate comes first because a model whose perception does not
recognise the task's starts cannot be identified or trusted there, however well it predicts the rest of the
log; the likelihood comes next because it already weighs visual similarity (σʸ is its observation noise)
and the dynamics together.
"""

from __future__ import annotations

import io
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.algorithm import NUMERICAL_ERRORS, describe_error
from lvspc_core.config import FilterConfig, PerceptionSource, RunConfig
from lvspc_core.contracts.protocol import episode_seed, evaluation_seed
from lvspc_core.contracts.registry import LookupFailed, Registry
from lvspc_core.contracts.safe_io import atomic_write_bytes, own_folder
from lvspc_core.contracts.specs import ComplexEnv, EnvSpec, Pairing
from lvspc_core.devices import resolve_device
from lvspc_core.filtering.gpukf import GPUKF
from lvspc_core.harness.results import atomic_write_json
from lvspc_core.harness.runner import ensure_perception
from lvspc_core.learning.sysid import identify
from lvspc_core.perception.ensemble import Ensemble, load_ensemble
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory

#: A model in regime on at least this share of the test starts passes the ranking's gate.
REGIME_GATE = 0.5
#: Images per ensemble call while scoring the log.
BATCH = 256
SELECTION_JSON = "selection.json"
SELECTION_PNG = "selection.png"


class SelectionError(ValueError):
    """``lvspc select`` cannot rank: the message names the problem and the fix."""


@dataclass(frozen=True)
class EnvLog:
    """The env's frames and the actions taken from them, per episode: row t of ``u[i]`` was applied after
    frame t of ``images[i]``; each episode keeps the frames it acted on (as D does), so ``len(images[i]) ==
    len(u[i])``."""

    env: str
    seed: int
    images: list[np.ndarray]  # each [T_i, C, H, W]
    u: list[np.ndarray]  # each [T_i, k]

    @property
    def frames(self) -> int:
        return sum(len(i) for i in self.images)


@dataclass(frozen=True)
class ModelScore:
    """One model's three measures on the log, and what produced them."""

    model: str
    renderer: str
    checkpoint: str
    sigma_ratio: float
    mean_sigma_y: list[float]  # per observed entry, world units
    log_likelihood: float  # nats per observed entry per transition, y in label-std units
    transitions: int
    in_regime_fraction: float
    in_regime: list[bool]  # per test task
    uncertainty_threshold: float
    rho: list[float]
    rho_nominal: list[float]
    sysid_reason: str
    likelihood_failure: str | None = None

    @property
    def passes_gate(self) -> bool:
        return self.in_regime_fraction >= REGIME_GATE


@dataclass(frozen=True)
class Selection:
    """The ranked models (best first) and the log they were scored on."""

    env: str
    steps: int
    seed: int
    episodes: int
    ranking: list[ModelScore]
    skipped: dict[str, str]  # installed models that cannot be paired with the env, and why

    def to_dict(self) -> dict[str, Any]:
        return {
            "env": self.env,
            "log": {"steps": self.steps, "seed": self.seed, "episodes": self.episodes},
            "rule": RANKING_RULE,
            "ranking": [{"rank": i + 1, **_finite_or_none(asdict(s))} for i, s in enumerate(self.ranking)],
            "skipped": dict(self.skipped),
        }


def _finite_or_none(row: dict[str, Any]) -> dict[str, Any]:
    """JSON has no inf or NaN: a measure that could not be computed is written as null."""
    return {k: None if isinstance(v, float) and not math.isfinite(v) else v for k, v in row.items()}


RANKING_RULE = (
    f"in regime on at least {REGIME_GATE:.0%} of the test starts first; then higher log_likelihood; "
    "then lower sigma_ratio"
)


def ranking_key(score: ModelScore) -> tuple[bool, float, float]:
    """Sort key, largest first: the gate, the likelihood (rounded to 1e-9 nats), then the lower σ ratio."""
    likelihood = score.log_likelihood if math.isfinite(score.log_likelihood) else -math.inf
    return (score.passes_gate, round(likelihood, 9), -score.sigma_ratio)


def rank(scores: Sequence[ModelScore]) -> list[ModelScore]:
    """The models best first, by :func:`ranking_key` (ties keep the given order)."""
    return sorted(scores, key=ranking_key, reverse=True)


# --------------------------------------------------------------------------------------------- candidates


def candidates(registry: Registry, env: str, models: Sequence[str] | None) -> tuple[list[Pairing], dict[str, str]]:
    """The pairings to score, and the installed models left out with the reason.

    Named ``models`` must each pair with ``env`` (else :class:`SelectionError`); without names, every installed
    model that has a renderer for the env's camera and a cost for the env is taken.
    """
    try:
        env_spec = registry.env(env)
    except LookupFailed as exc:
        raise SelectionError(str(exc).splitlines()[0] + " (`lvspc plugins` lists the installed envs)") from None
    pairings, skipped = [], {}
    for name in models if models else registry.names("model"):
        try:
            pairings.append(registry.pairing(name, env_spec.id))
        except LookupFailed as exc:
            reason = str(exc).splitlines()[0]
            if models:
                raise SelectionError(f"--models {name}: {reason}") from None
            skipped[name] = reason
    if not pairings:
        raise SelectionError(
            f"no installed simple model has a renderer and a cost for env {env_spec.id!r}: install a plugin that "
            "pairs one with it (`lvspc plugins` lists the models)"
        )
    return pairings, skipped


# --------------------------------------------------------------------------------------------- the log


def collect_log(env_spec: EnvSpec, steps: int, seed: int) -> EnvLog:
    """``steps`` env steps of uniformly random actions, episode i reset with :func:`episode_seed` (seed, i)."""
    rng = np.random.default_rng(seed)
    env: ComplexEnv = env_spec.factory()
    images: list[np.ndarray] = []
    actions: list[np.ndarray] = []
    try:
        episode, left = 0, steps
        while left > 0:
            episode += 1
            obs, _ = env.reset(seed=episode_seed(seed, episode))
            frames, us = [], []
            for _ in range(min(left, env_spec.max_steps)):
                u = rng.uniform(env.action_low, env.action_high)
                frames.append(np.asarray(obs, dtype=np.float32).copy())
                us.append(np.asarray(u, dtype=np.float64))
                obs, _, terminated, truncated, _ = env.step(u)
                if terminated or truncated:
                    break
            left -= len(frames)
            images.append(np.stack(frames))
            actions.append(np.stack(us).reshape(len(us), -1))
    finally:
        env.close()
    return EnvLog(env_spec.id, seed, images, actions)


def task_start_images(env_spec: EnvSpec) -> np.ndarray:
    """The first frame of every test task, reset as evaluations reset it: ``[tasks, C, H, W]``."""
    env: ComplexEnv = env_spec.factory()
    try:
        frames = [env.reset(seed=evaluation_seed(i), options={"task": dict(t)})[0] for i, t in enumerate(env.test_tasks())]
    finally:
        env.close()
    return np.stack([np.asarray(f, dtype=np.float32) for f in frames])


# --------------------------------------------------------------------------------------------- the measures


def _predict(ensemble: Ensemble, images: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(μʸ, σʸ²) ``[B, m]`` in world units, float64, in batches of :data:`BATCH`."""
    mus, variances = [], []
    for start in range(0, len(images), BATCH):
        mu, var = ensemble.predict(images[start : start + BATCH])
        mus.append(mu.double().cpu().numpy())
        variances.append(var.double().cpu().numpy())
    return np.concatenate(mus), np.concatenate(variances)


def one_step_log_likelihood(
    pairing: Pairing, rho: np.ndarray, trajectories: Sequence[Trajectory], filter_config: FilterConfig, label_std: np.ndarray
) -> tuple[float, int]:
    """(nats per observed entry per transition with y in units of ``label_std``, transitions): the module
    docstring's ``log_likelihood``, through the GP-UKF of the online loop without a GP."""
    model = pairing.model
    m, n = model.observation_dim, model.state_dim
    dyn = SymbolicDynamics.from_model(model)
    rho_t = torch.as_tensor(rho, dtype=torch.float64)
    ukf = GPUKF(lambda z, u: dyn(z, u, rho_t), m, filter_config, state_dim=n)
    total, count = 0.0, 0
    for traj in trajectories:
        mu, var, u = (torch.as_tensor(a, dtype=torch.float64) for a in (traj.mu_y, traj.var_y, traj.u))
        belief = ukf.initial_belief(mu[0], var[0], model.unobserved_initial_std)
        for t in range(len(traj) - 1):
            ahead = ukf.predict(belief, u[t])
            try:
                predictive = torch.distributions.MultivariateNormal(ahead.mean[:m], ahead.cov[:m, :m] + torch.diag(var[t + 1]))
            except ValueError as exc:  # torch's check of the mean and covariance: NaN, inf or not positive definite
                raise FloatingPointError(f"the one-step prediction at transition {t} is no Gaussian ({exc})") from exc
            total += float(predictive.log_prob(mu[t + 1]))
            count += 1
            belief = ukf.update(ahead, mu[t + 1], var[t + 1])
    if count == 0:
        return math.nan, 0
    return (total / count + float(np.sum(np.log(label_std)))) / m, count


def score_model(
    pairing: Pairing, config: RunConfig, log: EnvLog, starts: np.ndarray, progress: bool, say: Callable[[str], None]
) -> ModelScore:
    """The three measures of one model on ``log`` and the test ``starts`` (module docstring)."""
    model = pairing.model
    device = resolve_device(config.device)
    checkpoint = ensure_perception(pairing, PerceptionSource.of(config), device, progress, say)
    ensemble = load_ensemble(checkpoint, model, pairing.renderer.image_spec, device)
    label_std = np.asarray(ensemble.normaliser.std, dtype=np.float64)
    predicted = [_predict(ensemble, images) for images in log.images]
    sigma = np.concatenate([np.sqrt(var) for _, var in predicted])
    trajectories = [Trajectory(mu, var, u) for (mu, var), u in zip(predicted, log.u, strict=True)]
    nominal = model.nominal_parameters.copy()
    usable = [t for t in trajectories if len(t) > config.sysid.window]
    if model.parameter_dim == 0:
        rho, reason = nominal, "the model has no parameters ρ"
    elif not usable:
        rho, reason = nominal, f"no log episode is longer than sysid.window = {config.sysid.window}: raise --steps"
    else:
        result = identify(model, usable, config.sysid, nominal)
        rho, reason = np.asarray(result.rho, dtype=np.float64), result.reason
    failure = None
    try:
        likelihood, transitions = one_step_log_likelihood(pairing, rho, trajectories, config.filter, label_std)
    except NUMERICAL_ERRORS as exc:  # a model whose prediction breaks the filter explains nothing
        likelihood, transitions, failure = -math.inf, 0, describe_error(exc)
    _, start_var = _predict(ensemble, starts)
    alpha = config.sysid.uncertainty_threshold
    in_regime = [bool(v) for v in np.sqrt(start_var).mean(axis=1) <= alpha]
    return ModelScore(
        model=model.name,
        renderer=pairing.renderer.name,
        checkpoint=str(checkpoint),
        sigma_ratio=float(np.mean(sigma / label_std)),
        mean_sigma_y=[float(v) for v in sigma.mean(axis=0)],
        log_likelihood=float(likelihood),
        transitions=transitions,
        in_regime_fraction=float(np.mean(in_regime)) if in_regime else math.nan,
        in_regime=in_regime,
        uncertainty_threshold=alpha,
        rho=[float(v) for v in rho],
        rho_nominal=[float(v) for v in nominal],
        sysid_reason=reason,
        likelihood_failure=failure,
    )


# --------------------------------------------------------------------------------------------- the command


def select(
    registry: Registry,
    config: RunConfig,
    env: str,
    models: Sequence[str] | None = None,
    steps: int = 200,
    seed: int = 0,
    checkpoints: Mapping[str, str] | None = None,
    out: Path | None = None,
    progress: bool = False,
    say: Callable[[str], None] = lambda _: None,
) -> Selection:
    """Score every candidate model on one log of ``env`` and rank them (module docstring).

    ``config`` supplies the perception, sysid and filter settings of every model (``model``/``env`` are
    replaced per candidate); ``checkpoints`` gives a model's ensemble checkpoint instead of the cache. The
    output folder ``out``, if given, is claimed (:func:`~lvspc_core.contracts.safe_io.own_folder`) once the input is
    known to be valid and before anything is collected or trained, so a foreign folder is refused up front.
    """
    pairings, skipped = candidates(registry, env, models)
    checkpoints = dict(checkpoints or {})
    unknown = sorted(set(checkpoints) - {p.model.name for p in pairings})
    if unknown:
        raise SelectionError(f"--checkpoint names {', '.join(unknown)}, which is not among the ranked models; drop it or add it to --models")
    if steps < 2:
        raise SelectionError(f"--steps must be at least 2 (one transition), got {steps}")
    if out is not None:
        claim(out)
    env_spec = pairings[0].env
    log = collect_log(env_spec, steps, seed)
    starts = task_start_images(env_spec)
    scores = []
    for pairing in pairings:
        name = pairing.model.name
        say(f"select: scoring {name} on {log.frames} frames of {env_spec.id}")
        per_model = config.model_copy(
            update={"model": name, "env": env_spec.id, "perception_checkpoint": checkpoints.get(name, config.perception_checkpoint)}
        )
        scores.append(score_model(pairing, per_model, log, starts, progress, say))
    return Selection(env_spec.id, steps, seed, len(log.images), rank(scores), skipped)


def table(selection: Selection) -> str:
    """The ranking as a fixed-width text table (stdout)."""
    header = ("rank", "model", "in regime", "log-lik/dim", "σ ratio", "ρ (identified)")
    rows = [
        (
            str(i + 1),
            s.model,
            f"{sum(s.in_regime)}/{len(s.in_regime)}",
            f"{s.log_likelihood:.3f}",
            f"{s.sigma_ratio:.3f}",
            "[" + ", ".join(f"{v:.3g}" for v in s.rho) + "]",
        )
        for i, s in enumerate(selection.ranking)
    ]
    widths = [max(len(h), *(len(r[c]) for r in rows)) for c, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths)).rstrip()]
    lines += ["  ".join(v.ljust(w) for v, w in zip(r, widths)).rstrip() for r in rows]
    lines.append(f"env {selection.env}: {selection.steps} random steps in {selection.episodes} episodes, seed {selection.seed}; rule: {RANKING_RULE}")
    lines += [f"skipped {name}: {why}" for name, why in selection.skipped.items()]
    return "\n".join(lines)


def plot(selection: Selection, path: Path) -> None:
    """One figure, one panel per measure, the models in rank order (best at the top)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = [s.model for s in selection.ranking][::-1]
    panels = (
        ("in regime (share of test starts; higher)", [s.in_regime_fraction for s in selection.ranking][::-1]),
        ("one-step log-likelihood (nats/dim; higher)", [s.log_likelihood for s in selection.ranking][::-1]),
        ("σ ratio (σʸ / label std; lower)", [s.sigma_ratio for s in selection.ranking][::-1]),
    )
    fig, axes = plt.subplots(1, 3, figsize=(11, 0.6 * len(names) + 1.6), sharey=True)
    for ax, (title, values) in zip(axes, panels):
        ax.barh(names, [v if math.isfinite(v) else 0.0 for v in values], color="tab:blue")
        ax.set_title(title, fontsize=9)
        ax.grid(axis="x", alpha=0.3)
    fig.suptitle(f"simple models for {selection.env} (best at the top)", fontsize=10)
    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def claim(out: Path) -> None:
    """Make ``out`` a selection folder, or refuse one that holds someone else's files (never overwrite them);
    ``lvspc select`` always marked its folders, so no unmarked folder counts as its own."""
    own_folder(out, "selection")


def write(selection: Selection, out: Path) -> tuple[Path, Path]:
    """``selection.json`` and ``selection.png`` in ``out`` (claimed first; atomic writes)."""
    claim(out)
    atomic_write_json(out / SELECTION_JSON, selection.to_dict())
    plot(selection, out / SELECTION_PNG)
    return out / SELECTION_JSON, out / SELECTION_PNG
