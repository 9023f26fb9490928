"""Algorithm 1 (the LVSPC loop) and Algorithm 2 (one rollout) of the paper, wiring the plugins' components.

Per run: offline perception (a cached, compatible ensemble is reused), then for k = 1..K training episodes:
roll out with the current transition distribution p_z, add the episode to D, identify ρ, fit the GP; β rises
linearly from 0 to β_max over the first episodes; every ``eval_every`` episodes (and before the first) the
current controller is evaluated on the environment's fixed test tasks, without learning from them.

After every training episode the whole learned state (ρ, the GP, D, RNG states, metrics) is saved atomically,
so ``resume=True`` continues from the last completed episode and every episode appears once in the metrics.

Numerical trouble is local: a NaN/inf or a failed factorisation in perception, filtering or MPPI ends that
episode as a failure whose ``failure_reason`` names the stage and step; one in system identification or the GP
fit skips that learning step (``sysid_failure`` / ``gp_failure`` in the metrics) and keeps the previous ρ/GP.
Wall-clock figures go to ``timings.jsonl`` only, so ``metrics.jsonl`` is reproducible for a seed.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
import json
import math
import os
import random
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from filelock import FileLock, Timeout
from tqdm.auto import tqdm

from lvspc_core import __version__
from lvspc_core.config import RESUME_FREE_FIELDS, ConfigError, RunConfig, config_to_dict, resolve_config
from lvspc_core.control.mppi import MPPI
from lvspc_core.devices import resolve_device, resolve_dtype
from lvspc_core.filtering.gpukf import GPUKF
from lvspc_core.learning.gp import TransitionGP
from lvspc_core.learning.sysid import identify
from lvspc_core.perception.data import collect_dataset
from lvspc_core.perception.ensemble import Ensemble, load_ensemble
from lvspc_core.perception.training import train_ensemble
from lvspc_core.plugins import Registry
from lvspc_core.results import RunDirectory, atomic_write_json, plot_success, read_jsonl
from lvspc_core.safe_io import ArtifactError, contained, sha256_file
from lvspc_core.specs import ComplexEnv, Pairing, TaskCostSpec
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.trajectory import Trajectory
from lvspc_core.variants import VARIANTS


class RunError(RuntimeError):
    """A run cannot start or continue; the message says why and what to do."""


def _numerical_errors() -> tuple[type[BaseException], ...]:
    """Exceptions that mean "the numbers went bad" (not a bug): they fail an episode, never the run."""
    errors: list[type[BaseException]] = [ArithmeticError, torch.linalg.LinAlgError]
    try:
        from linear_operator.utils.errors import NanError, NotPSDError

        errors += [NanError, NotPSDError]
    except ImportError:  # pragma: no cover - gpytorch always brings linear_operator
        pass
    return tuple(errors)


NUMERICAL_ERRORS = _numerical_errors()


def _finite(value: Any) -> bool:
    """True if every number in a (nested) tensor / array / float / mapping / sequence value is finite."""
    if isinstance(value, torch.Tensor):
        return bool(torch.isfinite(value).all()) if value.is_floating_point() or value.is_complex() else True
    if isinstance(value, np.ndarray):
        return bool(np.isfinite(value).all()) if np.issubdtype(value.dtype, np.inexact) else True
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, Mapping):
        return all(_finite(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(_finite(v) for v in value)
    return True


def _describe_error(exc: BaseException) -> str:
    name = type(exc).__name__.lstrip("_")  # torch raises a private _LinAlgError subclass
    text = str(exc).strip().splitlines()
    return f"{name}: {text[0][:200]}" if text else name


@dataclass
class EpisodeResult:
    """What one rollout produced: the data for D and the numbers for the metrics."""

    trajectory: Trajectory
    success: bool
    steps: int
    env_cost: float
    events: dict[str, int]
    failure_reason: str | None
    wall_time_s: float
    step_time_s: float
    frames: list[dict[str, Any]] = field(default_factory=list)
    task: dict[str, Any] | None = None


def beta_for_episode(episode: int, beta_max: float, ramp_episodes: int) -> float:
    """β for training episode ``episode`` (1-based): 0 at the first, β_max from episode ``ramp_episodes`` on."""
    if ramp_episodes <= 1:
        return beta_max
    return beta_max * min(1.0, max(0, episode - 1) / (ramp_episodes - 1))


def cost_weights(config: RunConfig, cost: TaskCostSpec) -> tuple[float, float]:
    """(β_max, MPPI's λ) of a run: the config's where set, else the task cost's own (TaskCostSpec)."""
    beta_max = config.beta_max if config.beta_max is not None else cost.beta_max
    temperature = config.mppi.temperature if config.mppi.temperature is not None else cost.temperature
    return float(beta_max), float(temperature)


def default_cache_dir() -> Path:
    return Path(os.environ.get("LVSPC_CACHE", Path.home() / ".cache" / "lvspc"))


# ------------------------------------------------------------------------------------------- perception


def perception_key(pairing: Pairing, config: RunConfig) -> str:
    """Digest of everything that determines the trained ensemble; equal keys can share one checkpoint.

    The versions in it are lvspc-core's and those of the plugins that provide the model and the renderer (the
    data and the network come from them only): releasing an unrelated plugin does not invalidate the cache.
    """
    material = {
        "model": pairing.model.name,
        "renderer": pairing.renderer.name,
        "image": pairing.renderer.image_spec.to_dict(),
        "providers": {"lvspc-core": __version__, **{k: pairing.providers[k] for k in ("model", "renderer")}},
        "perception": config.perception.model_dump(mode="json"),
        "seed": config.perception_seed,
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:16]


def ensure_perception(
    pairing: Pairing,
    config: RunConfig,
    device: torch.device,
    progress: bool,
    log: Callable[[str], None],
) -> Path:
    """The ensemble checkpoint for this run: given, cached, or collected and trained now.

    A file lock in the cache folder makes concurrent runs with the same key (two ``lvspc run`` at once, or
    sweep workers) train it once: the others wait for it and then reuse it, instead of writing the same
    data chunks at the same time.
    """
    if config.perception_checkpoint:
        path = Path(config.perception_checkpoint)
        if not path.exists():
            raise RunError(f"perception_checkpoint {str(path)!r} does not exist")
        return path
    cache = Path(config.cache_dir) if config.cache_dir else default_cache_dir()
    folder = cache / "perception" / f"{pairing.model.name}-{pairing.renderer.name}-{perception_key(pairing, config)}"
    ready = folder / "ready.json"
    folder.mkdir(parents=True, exist_ok=True)
    lock = FileLock(folder / "training.lock")
    try:
        lock.acquire(timeout=0)
    except Timeout:
        log(f"perception: another process is training the ensemble in {folder}; waiting for it")
        lock.acquire()
    try:
        if ready.exists():
            checkpoint = verified_checkpoint(folder)
            log(f"perception: reusing {checkpoint}")
            return checkpoint
        log(f"perception: collecting simple-model data and training the ensemble in {folder}")
        data = collect_dataset(
            pairing.model, pairing.renderer, config.perception, folder / "data", config.perception_seed, progress=progress
        )
        checkpoint = train_ensemble(
            data,
            pairing.model,
            pairing.renderer.image_spec,
            config.perception,
            folder,
            config.perception_seed,
            device,
            progress=progress,
        )
        atomic_write_json(
            ready, {"checkpoint": Path(checkpoint).relative_to(folder).as_posix(), "sha256": sha256_file(checkpoint)}
        )
        return Path(checkpoint)
    finally:
        lock.release()


def verified_checkpoint(folder: Path) -> Path:
    """The checkpoint a cache entry's ``ready.json`` names, once it is shown to lie inside the entry and to
    match the sha256 recorded when it was trained (a cache may be shared: nothing else is loaded from it)."""
    ready = folder / "ready.json"
    rebuild = f"delete {folder} and run again to retrain it"
    try:
        entry = json.loads(ready.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{ready} is not valid JSON ({exc}); {rebuild}") from None
    if not isinstance(entry, dict) or not isinstance(entry.get("checkpoint"), str):
        raise ArtifactError(f"{ready} names no checkpoint; {rebuild}")
    if "sha256" not in entry:
        raise ArtifactError(f"{ready} was written by an older lvspc (pickle-based checkpoint, no sha256); {rebuild}")
    checkpoint = contained(folder, entry["checkpoint"])
    if not checkpoint.is_file():
        raise ArtifactError(f"{checkpoint}, named by {ready}, does not exist; {rebuild}")
    if sha256_file(checkpoint) != entry["sha256"]:
        raise ArtifactError(f"{checkpoint} does not match the sha256 recorded in {ready} (changed or damaged); {rebuild}")
    return checkpoint


# ------------------------------------------------------------------------------------------- the loop


class Controller:
    """The online part of LVSPC for one (model, env) pairing: ensemble → GP-UKF → MPPI, plus learning."""

    def __init__(self, pairing: Pairing, config: RunConfig, ensemble: Ensemble, device: torch.device, dtype: torch.dtype):
        self.pairing = pairing
        self.config = config
        self.ensemble = ensemble
        self.device = device
        self.dtype = dtype
        self.model = pairing.model
        self.dyn = SymbolicDynamics.from_model(self.model)
        self.variant = VARIANTS[config.variant]
        self.rho = self.model.nominal_parameters.copy()
        self.gp: TransitionGP | None = None
        self.generator = torch.Generator(device="cpu").manual_seed(config.seed)
        self.cost_spec = pairing.cost
        self.beta_max, temperature = cost_weights(config, pairing.cost)
        self.mppi_config = config.mppi.model_copy(update={"temperature": temperature})
        self.lower = torch.tensor(self.model.control_lower, dtype=dtype, device=device)
        self.upper = torch.tensor(self.model.control_upper, dtype=dtype, device=device)

    # the current transition distribution p_z ------------------------------------------------------
    def dynamics(self) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
        rho = torch.as_tensor(self.rho, dtype=self.dtype, device=self.device)
        dyn = self.dyn.fused if self.config.compile_dynamics else self.dyn
        return lambda z, u: dyn(z, u, rho)

    def rollout(self, env: ComplexEnv, task: Mapping[str, Any] | None, seed: int, beta: float, max_steps: int, record: bool = False) -> EpisodeResult:
        """Algorithm 2: act until the goal, a failure, or the time limit; return the episode's data."""
        cfg = self.config
        started = time.perf_counter()
        options = {"task": dict(task)} if task is not None else None
        obs, info = env.reset(seed=seed, options=options)
        cost = self.cost_spec.factory(info["task"], self.device, self.dtype)
        dynamics = self.dynamics()
        filter_gp = self.gp if self.variant.gp_in_filter else None
        ukf = GPUKF(dynamics, self.model.observation_dim, cfg.filter, transition=filter_gp, state_dim=self.model.state_dim)
        mppi = MPPI(
            dynamics,
            self.model.control_lower,
            self.model.control_upper,
            self.mppi_config,
            generator=self.generator,
            device=self.device,
            dtype=self.dtype,
            transition=self.gp if self.variant.gp_in_control else None,
        )
        mppi.reset()
        belief = None
        u_prev: torch.Tensor | None = None
        mu_ys, var_ys, us = [], [], []
        events: dict[str, int] = {}
        env_cost = 0.0
        success, failure = False, None
        frames: list[dict[str, Any]] = []
        control_time = 0.0
        steps = 0
        task_info = dict(info["task"]) if isinstance(info.get("task"), Mapping) else None
        for steps in range(1, max_steps + 1):
            tick = time.perf_counter()
            stage = "perception"
            try:
                image = torch.as_tensor(obs, dtype=torch.float32, device=self.device).unsqueeze(0)
                with torch.inference_mode():
                    mu, var = self.ensemble.predict(image)
                mu = mu[0].to(self.dtype)
                var = var[0].to(self.dtype)
                if not (_finite(mu) and _finite(var)):
                    failure = f"non-finite ensemble output (perception) at step {steps}"
                    break
                stage = "filtering"
                if cfg.filter.sample_observation:
                    noise = torch.randn(mu.shape, generator=self.generator, dtype=self.dtype).to(self.device)
                    y = mu + var.sqrt() * noise
                else:
                    y = mu
                if belief is None:
                    belief = ukf.initial_belief(y, var, self.model.unobserved_initial_std)
                else:
                    belief = ukf.step(belief, u_prev, y, var)
                if not (_finite(belief.mean) and _finite(belief.cov)):
                    failure = f"non-finite belief (filtering, GP-UKF) at step {steps}"
                    break
                stage = "control"
                u = mppi.command(belief.mean, cost, beta)
                # Only u: MPPI already gives non-finite sample costs zero weight, and reading last_cost
                # would force the lazy plan evaluation (a second rollout) at every step.
                if not _finite(u):
                    failure = f"non-finite control (control, MPPI) at step {steps}"
                    break
            except NUMERICAL_ERRORS as exc:
                failure = f"numerical error ({stage}) at step {steps}: {_describe_error(exc)}"
                break
            finally:
                control_time += time.perf_counter() - tick
            mu_ys.append(mu.detach().cpu().numpy())
            var_ys.append(var.detach().cpu().numpy())
            us.append(u.detach().cpu().numpy())
            if record:
                frames.append(
                    {
                        "image": obs.copy(),
                        "mu_y": mu_ys[-1],
                        "sigma_y": np.sqrt(var_ys[-1]),
                        "belief": belief.mean.detach().cpu().numpy(),
                        "plan": mppi.last_rollout.detach().cpu().numpy(),
                        "plan_sigma": mppi.last_sigma.detach().cpu().numpy(),
                    }
                )
            obs, _, terminated, truncated, info = env.step(u.detach().cpu().numpy().astype(np.float64))
            u_prev = u
            env_cost += float(info["env_cost"])
            for name, happened in info["events"].items():
                events[name] = events.get(name, 0) + int(bool(happened))
            if info["goal_reached"]:
                success = True
                break
            if info["failed"]:
                failure = info.get("failure_reason") or "failed"
                break
            if terminated or truncated:
                # Gymnasium: truncated = the env's own time limit; terminated without goal or failure = other end
                failure = "time limit" if truncated and not terminated else "terminated by the environment"
                break
        else:
            failure = "time limit"
        m, k = self.model.observation_dim, self.model.control_dim
        trajectory = Trajectory(
            np.asarray(mu_ys, dtype=np.float64).reshape(-1, m),
            np.asarray(var_ys, dtype=np.float64).reshape(-1, m),
            np.asarray(us, dtype=np.float64).reshape(-1, k),
        )
        return EpisodeResult(
            trajectory,
            success,
            steps,
            env_cost,
            events,
            None if success else failure,
            time.perf_counter() - started,
            control_time / max(1, len(us)),
            frames,
            task_info,
        )

    def learn(self, data: list[Trajectory], progress: bool) -> dict[str, Any]:
        """After an episode: system identification of ρ, then the GP fit (each only if the variant learns it)."""
        cfg = self.config
        stats: dict[str, Any] = {}
        usable = [t for t in data if len(t) > cfg.sysid.window]
        tick = time.perf_counter()
        if self.variant.identify_parameters and self.model.parameter_dim > 0 and usable:
            try:
                result = identify(self.model, usable, cfg.sysid, self.rho, progress=progress)
                rho = np.asarray(result.rho, dtype=np.float64)
                if not _finite(rho):
                    raise FloatingPointError(f"system identification returned ρ = {rho.tolist()}")
            except NUMERICAL_ERRORS as exc:
                stats["sysid_failure"] = f"{_describe_error(exc)}; kept ρ = {self.rho.tolist()}"
            else:
                self.rho = rho
                stats["sysid"] = {
                    "windows_used": result.windows_used,
                    "windows_dropped": result.windows_dropped,
                    "nll_before": result.nll_before,
                    "nll_after": result.nll_after,
                    "p_value": result.p_value,
                    "fitted_rho": result.fitted_rho.tolist(),
                    "reason": result.reason,
                }
        stats["sysid_time_s"] = time.perf_counter() - tick
        tick = time.perf_counter()
        if self.variant.learns_gp and any(len(t) > 1 for t in data):
            previous = copy.deepcopy(self.gp.state_dict()) if self.gp is not None else None
            try:
                if self.gp is None:
                    self.gp = TransitionGP.create(
                        self.model.state_dim,
                        self.model.control_dim,
                        cfg.gp,
                        free_mean=self.variant.free_mean,
                        device=self.device,
                        dtype=self.dtype,
                    )
                fit = self.gp.fit(
                    [t for t in data if len(t) > 1],
                    self.dynamics(),
                    cfg.filter,
                    self.model.unobserved_initial_std,
                    generator=self.generator,
                    progress=progress,
                )
                # Parameters only: buffers such as a constraint's upper bound are legitimately inf.
                if not (_finite(fit.get("loss_final")) and all(_finite(q) for q in self.gp.parameters())):
                    raise FloatingPointError("the GP fit produced a non-finite loss or parameters")
            except NUMERICAL_ERRORS as exc:
                kept = "the previous GP" if previous is not None else "no GP"
                stats["gp_failure"] = f"{_describe_error(exc)}; kept {kept}"
                if previous is None:
                    self.gp = None
                else:
                    self.gp.load_state_dict(previous)
            else:
                # Durations are not reproducible: they go to timings.jsonl, not to the metrics.
                stats["gp"] = {k: v for k, v in fit.items() if isinstance(v, (int, float, str)) and not k.endswith("time_s")}
        stats["gp_time_s"] = time.perf_counter() - tick
        return stats

    # state for checkpoints ------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "rho": self.rho.copy(),
            "gp": self.gp.state_dict() if self.gp is not None else None,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        self.rho = np.asarray(state["rho"], dtype=np.float64)
        self.generator.set_state(state["generator"])
        if state["gp"] is not None:
            self.gp = TransitionGP.create(
                self.model.state_dim,
                self.model.control_dim,
                self.config.gp,
                free_mean=self.variant.free_mean,
                device=self.device,
                dtype=self.dtype,
            )
            self.gp.load_state_dict(state["gp"])


def _episode_seed(run_seed: int, episode: int) -> int:
    return run_seed * 100_003 + episode


def evaluation_seed(task_index: int) -> int:
    """Evaluations use the same reset seed per test task in every run, so runs compare like for like."""
    return 1_000_000 + task_index


def evaluate(controller: Controller, env: ComplexEnv, tasks: list[dict[str, Any]], beta: float, max_steps: int) -> dict[str, Any]:
    """Success rate of the current controller on the fixed test tasks (nothing is learned from them), and each
    task's outcome with its env events (steps on which each happened, e.g. the rope's snags)."""
    outcomes = []
    for i, task in enumerate(tasks):
        result = controller.rollout(env, task, evaluation_seed(i), beta, max_steps)
        outcomes.append(
            {"task": i, "success": result.success, "steps": result.steps, "failure_reason": result.failure_reason, "events": result.events}
        )
    rate = sum(o["success"] for o in outcomes) / max(1, len(outcomes))
    return {"success_rate": rate, "tasks": outcomes}


def _seed_globals(seed: int) -> None:
    """Seed the global RNGs a library might draw from (the controller's own generator is separate)."""
    torch.manual_seed(seed)
    np.random.seed(seed % 2**32)
    random.seed(seed)


def _global_rng_state() -> dict[str, Any]:
    return {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}


def _set_global_rng_state(state: Mapping[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])


def run(
    config: RunConfig,
    out: Path,
    registry: Registry,
    resume: bool = False,
    progress: bool = True,
    resume_overrides: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Run LVSPC (Algorithm 1) and write the run directory ``out``; returns the summary.

    With ``resume``, ``config`` is ignored: the stored configuration is reloaded, and ``resume_overrides``
    (top-level or dotted keys, as ``--set`` takes them) may replace its
    :data:`~lvspc_core.config.RESUME_FREE_FIELDS` and raise ``episodes`` (which extends a finished run); an
    override that would change any other field raises RunError naming it, rather than being dropped.

    The run directory's lock is held throughout, so a second process (say, an orphaned sweep worker still
    running it) makes this raise :class:`~lvspc_core.results.RunBusyError` instead of interleaving writes.
    """
    out = Path(out)
    if resume and not RunDirectory(out).exists():
        raise RunError(f"--resume: {out} holds no run (no config.json); start one with --out {out}")
    with RunDirectory(out).lock():
        RunDirectory(out).remove_temporaries()
        return _run(config, out, registry, resume, progress, dict(resume_overrides or {}))


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


#: What a resumed run may change besides the resume-free fields: more episodes extend it.
RESUME_EXTENDS = frozenset({"episodes"})


def _resumed_config(rundir: RunDirectory, overrides: Mapping[str, Any]) -> RunConfig:
    """The stored configuration with ``overrides`` applied, refusing any that changes what the run computes."""
    stored = rundir.load_config()
    try:
        config = resolve_config(preset=stored.preset, overrides={**_flatten(config_to_dict(stored)), **overrides})
    except ConfigError as exc:
        raise RunError(f"--resume {rundir.root}: {exc}") from None
    before, after = _flatten(config_to_dict(stored)), _flatten(config_to_dict(config))
    changed = sorted(k for k in after if after[k] != before.get(k) and k not in RESUME_FREE_FIELDS | RESUME_EXTENDS)
    if changed:
        what = ", ".join(f"{k}={before.get(k)!r} (asked: {after[k]!r})" for k in changed)
        raise RunError(
            f"--resume {rundir.root}: the run was made with {what}; a resumed run keeps its configuration except "
            f"{sorted(RESUME_FREE_FIELDS | RESUME_EXTENDS)}: drop those options, or start a new run with another --out"
        )
    done = len(read_jsonl(rundir.metrics))
    if config.episodes < done:
        raise RunError(f"--resume {rundir.root}: it has {done} episodes already; --episodes must be at least {done}")
    return config


def _run(
    config: RunConfig, out: Path, registry: Registry, resume: bool, progress: bool, overrides: dict[str, Any]
) -> dict[str, Any]:
    rundir = RunDirectory(out)
    log = (lambda msg: tqdm.write(msg)) if progress else (lambda msg: None)
    if overrides and not resume:
        raise RunError("resume_overrides apply to a resumed run only")
    if resume:  # run() has checked that the directory holds a run
        config = _resumed_config(rundir, overrides)
    elif rundir.exists() and (rundir.metrics.exists() or rundir.state.exists()):
        raise RunError(
            f"{out} already holds a run; continue it with `lvspc run --resume {out}` or choose another --out"
        )
    torch.manual_seed(config.seed)
    device = resolve_device(config.device)
    dtype = resolve_dtype(config.dtype)
    pairing = registry.pairing(config.model, config.env)
    versions = registry.versions()
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(rundir.config, config_to_dict(config))
    atomic_write_json(rundir.plugins, {"providers": dict(pairing.providers), "versions": versions})

    timings: dict[str, float] = {"perception_s": 0.0, "rollout_s": 0.0, "sysid_s": 0.0, "gp_s": 0.0, "evaluation_s": 0.0}
    tick = time.perf_counter()
    checkpoint = ensure_perception(pairing, config, device, progress, log)
    ensemble = load_ensemble(checkpoint, pairing.model, pairing.renderer.image_spec, device)
    timings["perception_s"] += time.perf_counter() - tick
    # Training the ensemble (or finding it cached) must not change what follows: reseed after it.
    _seed_globals(config.seed)

    controller = Controller(pairing, config, ensemble, device, dtype)
    env = pairing.env.factory()
    max_steps = config.max_steps or pairing.env.max_steps
    tasks = env.test_tasks()[: config.eval_tasks] if config.eval_tasks else env.test_tasks()
    _check_first_image(ensemble, env, _episode_seed(config.seed, 1), checkpoint)

    data: list[Trajectory] = []
    metrics: list[dict[str, Any]] = []
    evaluations: list[dict[str, Any]] = []
    episode_timings: list[dict[str, Any]] = []
    start_episode = 1
    state = rundir.load_state() if resume else None
    if state is not None:
        controller.load_state_dict(state["controller"])
        _set_global_rng_state(state["rng"])
        data = [Trajectory.from_dict(t) for t in state["data"]]
        metrics = list(state["metrics"])
        evaluations = list(state["evaluations"])
        timings = dict(state["timings"])
        episode_timings = list(state["episode_timings"])
        start_episode = int(state["episode"]) + 1
        log(f"resuming {out} after episode {state['episode']}")
    try:
        if not evaluations:
            tick = time.perf_counter()
            ev = evaluate(controller, env, tasks, beta_for_episode(1, controller.beta_max, config.beta_ramp_episodes), max_steps)
            timings["evaluation_s"] += time.perf_counter() - tick
            evaluations.append({"episode": 0, **ev})
            log(f"evaluation before training: success {ev['success_rate']:.0%} on {len(tasks)} test tasks")
        episodes = range(start_episode, config.episodes + 1)
        bar = tqdm(episodes, desc=f"{config.model}/{config.env} {config.variant}", disable=not progress, initial=start_episode - 1, total=config.episodes)
        for episode in bar:
            beta = beta_for_episode(episode, controller.beta_max, config.beta_ramp_episodes)
            record = episode in config.record_episodes
            result = controller.rollout(env, None, _episode_seed(config.seed, episode), beta, max_steps, record=record)
            timings["rollout_s"] += result.wall_time_s
            if record:
                rundir.save_episode(episode, result.frames, _episode_meta(config, controller, result, episode, beta))
            if len(result.trajectory) > 0:
                data.append(result.trajectory)
            stats = controller.learn(data, progress=False)
            sysid_s, gp_s = stats.pop("sysid_time_s"), stats.pop("gp_time_s")
            timings["sysid_s"] += sysid_s
            timings["gp_s"] += gp_s
            row = {
                "episode": episode,
                "success": result.success,
                "steps": result.steps,
                "env_cost": result.env_cost,
                "events": result.events,
                "failure_reason": result.failure_reason,
                "beta": beta,
                "rho": controller.rho.tolist(),
                **stats,
            }
            metrics.append(row)
            episode_timings.append(
                {
                    "episode": episode,
                    "rollout_s": result.wall_time_s,
                    "control_step_s": result.step_time_s,
                    "sysid_s": sysid_s,
                    "gp_s": gp_s,
                }
            )
            line = (
                f"episode {episode:3d}: {'success' if result.success else 'fail   '} in {result.steps:3d} steps"
                f" ({result.failure_reason or 'goal'}), β={beta:.2f}, ρ={np.array2string(controller.rho, precision=3)}"
                f", {1000 * result.step_time_s:.0f} ms/step"
            )
            log(line)
            if episode % config.eval_every == 0 or episode == config.episodes:
                tick = time.perf_counter()
                ev = evaluate(controller, env, tasks, beta_for_episode(episode + 1, controller.beta_max, config.beta_ramp_episodes), max_steps)
                timings["evaluation_s"] += time.perf_counter() - tick
                episode_timings[-1]["evaluation_s"] = time.perf_counter() - tick
                evaluations.append({"episode": episode, **ev})
                log(f"evaluation after {episode} episodes: success {ev['success_rate']:.0%}")
            _save(rundir, controller, data, metrics, evaluations, timings, episode_timings, episode, config)
    finally:
        env.close()
    summary = _write_summary(rundir, config, metrics, evaluations, timings, controller, checkpoint)
    return summary


def _check_first_image(ensemble: Ensemble, env: ComplexEnv, seed: int, checkpoint: Path) -> None:
    """Stop before the first episode if the ensemble's output on the env's first image is not finite: a broken
    ensemble would otherwise fail every episode and still "complete" the run."""
    obs, _ = env.reset(seed=seed)
    with torch.inference_mode():
        mu, var = ensemble.predict(torch.as_tensor(obs, dtype=torch.float32, device=ensemble.device).unsqueeze(0))
    if not (_finite(mu) and _finite(var)):
        raise RunError(
            f"the perception ensemble {checkpoint} gives non-finite output (μʸ={mu[0].tolist()}, σʸ²={var[0].tolist()}) "
            "on the environment's first image; retrain it (delete its cache entry, or pass another perception_checkpoint)"
        )


def _episode_meta(config: RunConfig, controller: Controller, result: EpisodeResult, episode: int, beta: float) -> dict[str, Any]:
    """What a video needs besides the frames: names, the task, the outcome."""
    model = controller.model
    return {
        "model": config.model,
        "env": config.env,
        "variant": config.variant,
        "seed": config.seed,
        "episode": episode,
        "beta": beta,
        "state_names": list(model.state_names),
        "observation_dim": model.observation_dim,
        "control_names": list(model.control_names),
        "dt": model.dt,
        "task": result.task,
        "success": result.success,
        "steps": result.steps,
        "failure_reason": result.failure_reason,
    }


def _save(rundir: RunDirectory, controller: Controller, data, metrics, evaluations, timings, episode_timings, episode: int, config: RunConfig) -> None:
    """Checkpoint, then the human-readable files (all atomic; the checkpoint is the source of truth)."""
    rundir.save_state(
        {
            "episode": episode,
            "controller": controller.state_dict(),
            "rng": _global_rng_state(),
            "data": [dataclasses.asdict(t) for t in data],  # arrays, stored as tensors (Trajectory.from_dict reads both)
            "metrics": metrics,
            "evaluations": evaluations,
            "timings": timings,
            "episode_timings": episode_timings,
        }
    )
    rundir.write_lines(rundir.metrics, metrics)
    rundir.write_lines(rundir.evaluations, evaluations)
    rundir.write_lines(rundir.timings, episode_timings)
    plot_success(evaluations, rundir.plot, f"{config.model}/{config.env} {config.variant} seed {config.seed}")


def _write_summary(rundir, config: RunConfig, metrics, evaluations, timings, controller: Controller, checkpoint: Path) -> dict[str, Any]:
    summary = {
        "model": config.model,
        "env": config.env,
        "variant": config.variant,
        "seed": config.seed,
        "episodes": len(metrics),
        "evaluations": [{"episode": e["episode"], "success_rate": e["success_rate"]} for e in evaluations],
        "training_success_rate": (sum(m["success"] for m in metrics) / len(metrics)) if metrics else math.nan,
        "final_rho": controller.rho.tolist(),
        # The values a None in config.json resolved to (the task cost's), as this run used them.
        "beta_max": controller.beta_max,
        "mppi_temperature": controller.mppi_config.temperature,
        "timings": timings,
        "perception_checkpoint": str(checkpoint),
    }
    atomic_write_json(rundir.summary, summary)
    return summary
