"""``lvspc run``: build LVSPC's learner for a run — its plugins, its perception ensemble (cached), its
controller — and hand it to Algorithm 1's loop (lvspc_core/harness/loop.py ``train``).

Each stage gets its own sections of the run's configuration: perception a :class:`PerceptionSource`, the
controller its :class:`~lvspc_core.algorithm.Settings` (:func:`controller_settings`). The protocol (seeds, β
schedule, evaluation cadence) is lvspc_core/contracts/protocol.py's; the records, checkpoints and resume are
lvspc_core/harness/recorder.py's. ``lvspc baseline`` (lvspc_core/harness/baseline.py) builds the other kind of
learner.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import torch
from tqdm.auto import tqdm

from lvspc_core import __version__
from lvspc_core.algorithm import Controller, LvspcLearner, Settings, finite
from lvspc_core.config import (
    RESUME_FREE_FIELDS,
    ConfigError,
    PerceptionConfig,
    PerceptionSource,
    RunConfig,
    config_to_dict,
    resolve_config,
)
from lvspc_core.contracts.protocol import episode_seed, evaluation_tasks
from lvspc_core.contracts.registry import Registry
from lvspc_core.contracts.safe_io import ArtifactError, LockHeld, contained, exclusive_lock, sha256_file
from lvspc_core.contracts.specs import ComplexEnv, Pairing
from lvspc_core.devices import resolve_device, resolve_dtype
from lvspc_core.harness.faults import armed, write_point
from lvspc_core.harness.live_view import LiveView
from lvspc_core.harness.loop import train
from lvspc_core.harness.recorder import RunRecorder, seed_globals
from lvspc_core.harness.results import RunDirectory, RunError, atomic_write_json
from lvspc_core.perception.cache import (
    ENTRY_FILE,
    TRAINING_LOCK,
    data_modules,
    default_cache_dir,
    entry_description,
    source_digest,
)
from lvspc_core.perception.data import collect_dataset
from lvspc_core.perception.ensemble import Ensemble, load_ensemble
from lvspc_core.perception.training import train_ensemble
from lvspc_core.switching import SwitchingController, SwitchingLearner
from lvspc_core.variants import VARIANTS


# ------------------------------------------------------------------------------------------- perception


def perception_key(pairing: Pairing, perception: PerceptionConfig, seed: int) -> str:
    """Digest of everything that determines the trained ensemble; equal keys can share one checkpoint.

    The versions in it are lvspc-core's and those of the plugins that provide the model and the renderer (the
    data and the network come from them only): releasing an unrelated plugin does not invalidate the cache.
    So is a digest of those plugins' package files, so that an edited renderer or model retrains even where
    its version stays the same (an editable install).
    """
    material = {
        "model": pairing.model.name,
        "renderer": pairing.renderer.name,
        "image": pairing.renderer.image_spec.to_dict(),
        "providers": {"lvspc-core": __version__, **{k: pairing.providers[k] for k in ("model", "renderer")}},
        "code": source_digest(data_modules(pairing)),
        "perception": perception.model_dump(mode="json"),
        "seed": seed,
    }
    return hashlib.sha256(json.dumps(material, sort_keys=True).encode()).hexdigest()[:16]


def ensure_perception(
    pairing: Pairing,
    source: PerceptionSource,
    device: torch.device,
    progress: bool,
    log: Callable[[str], None],
) -> Path:
    """The ensemble checkpoint for this run: given, cached, or collected and trained now.

    A file lock in the cache folder makes concurrent runs with the same key (two ``lvspc run`` at once, or
    sweep workers) train it once: the others wait for it and then reuse it, instead of writing the same
    data chunks at the same time.
    """
    if source.checkpoint is not None:
        if not source.checkpoint.exists():
            raise RunError(f"perception_checkpoint {str(source.checkpoint)!r} does not exist")
        return source.checkpoint
    cache = source.cache_dir or default_cache_dir()
    key = perception_key(pairing, source.settings, source.seed)
    folder = cache / "perception" / f"{pairing.model.name}-{pairing.renderer.name}-{key}"
    ready = folder / "ready.json"
    if ready.exists():  # written atomically after training: a trained entry needs no lock
        return _reuse(folder, log)
    with contextlib.ExitStack() as held:
        try:
            held.enter_context(exclusive_lock(folder / TRAINING_LOCK, wait=False))
        except LockHeld:
            log(f"perception: another process is training the ensemble in {folder}; waiting for it")
            held.enter_context(exclusive_lock(folder / TRAINING_LOCK))
        if ready.exists():
            return _reuse(folder, log)
        atomic_write_json(folder / ENTRY_FILE, entry_description(pairing, key))
        log(f"perception: collecting simple-model data and training the ensemble in {folder}")
        data = collect_dataset(pairing.model, pairing.renderer, source.settings, folder / "data", source.seed, progress=progress)
        checkpoint = train_ensemble(
            data, pairing.model, pairing.renderer.image_spec, source.settings, folder, source.seed, device, progress=progress
        )
        atomic_write_json(
            ready, {"checkpoint": Path(checkpoint).relative_to(folder).as_posix(), "sha256": sha256_file(checkpoint)}
        )
        return Path(checkpoint)


def _reuse(folder: Path, log: Callable[[str], None]) -> Path:
    checkpoint = verified_checkpoint(folder)
    log(f"perception: reusing {checkpoint}")
    return checkpoint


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


def controller_settings(config: RunConfig, pairing: Pairing) -> Settings:
    """The sections of ``config`` the controller reads, with the task cost's β_max and MPPI temperature where
    ``config`` leaves them unset."""
    beta_max = config.beta_max if config.beta_max is not None else pairing.cost.beta_max
    temperature = config.mppi.temperature if config.mppi.temperature is not None else pairing.cost.temperature
    return Settings(
        VARIANTS[config.variant],
        config.filter,
        config.mppi.model_copy(update={"temperature": float(temperature)}),
        config.sysid,
        config.gp,
        float(beta_max),
        config.seed,
        config.compile_dynamics,
    )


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
    running it) makes this raise :class:`~lvspc_core.harness.results.RunBusyError` instead of interleaving writes.
    """
    out = Path(out)
    armed()  # a malformed LVSPC_FAULT is refused before anything is written
    with RunDirectory(out).held_for_run(resume, f"start one with --out {out}"):
        return _run(config, out, registry, resume, progress, dict(resume_overrides or {}))


def _flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_flatten(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


#: The run's timing totals (``timings["perception_s"]``, ...).
STAGES = ("perception", "rollout", "sysid", "gp", "evaluation")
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
    done = rundir.completed_episodes()  # the state is the source of truth: metrics.jsonl is a copy of its records
    if config.episodes < done:
        raise RunError(f"--resume {rundir.root}: it has {done} episodes already; --episodes must be at least {done}")
    run_already = lambda episodes: sorted(e for e in episodes if e <= done)  # noqa: E731
    if run_already(config.record_episodes) != run_already(stored.record_episodes):
        raise RunError(
            f"--resume {rundir.root}: record_episodes may only add episodes after {done} (those run already are "
            f"recorded or not: {run_already(stored.record_episodes)}); drop the option, or start a new run"
        )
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
    pairing = registry.pairing(config.model, rundir.env_id(config.env, registry, resume), config.cost)
    switching = [registry.pairing(name, pairing.env.id, None) for name, _ in config.switch_entries]
    recorded_cost = rundir.recorded_cost() if resume else None
    if recorded_cost is not None and recorded_cost != pairing.cost.id:
        raise RunError(
            f"--resume {rundir.root}: the run planned with cost {recorded_cost}, but its configuration now resolves "
            f"to {pairing.cost.id}; install the plugin release that has {recorded_cost}, or start a new run"
        )
    out.mkdir(parents=True, exist_ok=True)
    if not resume:  # a resumed run's new configuration is stored once its state has been shown sound
        atomic_write_json(rundir.config, config_to_dict(config))
    # The env and cost ids as resolved (a bare --env means the latest installed version; no --cost, the model's
    # own cost): which task this run measured, and with which cost it planned.
    atomic_write_json(
        rundir.plugins,
        {
            "env": pairing.env.id,
            "cost": pairing.cost.id,
            "providers": dict(pairing.providers),
            "versions": registry.versions(),
            # the other models' cost and provider, when the run switches between models
            **({"switch_models": [{"model": p.model.name, "cost": p.cost.id, "provider": p.providers["model"]} for p in switching]} if switching else {}),
        },
    )
    write_point("config")
    live = LiveView(rundir.root, config.tensorboard)
    recorder = RunRecorder(rundir, f"{config.models_label}/{config.env} {config.variant} seed {config.seed}", STAGES, log, live=live)

    with recorder.timed("perception"):
        own = PerceptionSource.of(config)
        sources = [own, *(dataclasses.replace(own, checkpoint=Path(c) if c else None) for _, c in config.switch_entries)]
        checkpoints = [ensure_perception(p, source, device, progress, log) for p, source in zip([pairing, *switching], sources)]
        ensembles = [load_ensemble(c, p.model, p.renderer.image_spec, device) for c, p in zip(checkpoints, [pairing, *switching])]
    seed_globals(config.seed)  # training the ensemble (or finding it cached) must not change what follows
    controllers = [Controller(p, e, controller_settings(config, p), device, dtype) for p, e in zip([pairing, *switching], ensembles)]
    env = pairing.env.factory()
    for ensemble, checkpoint in zip(ensembles, checkpoints):
        _check_first_image(ensemble, env, episode_seed(config.seed, 1), checkpoint)
    names = {"model": config.model, "env": config.env, "variant": config.variant, "seed": config.seed}
    controller: Controller | SwitchingController = SwitchingController(controllers) if switching else controllers[0]
    learner = (SwitchingLearner if switching else LvspcLearner)(
        controller,  # type: ignore[arg-type]
        env,
        evaluation_tasks(env.test_tasks(), config.eval_tasks),
        config.seed,
        config.beta_ramp_episodes,
        config.max_steps or pairing.env.max_steps,
        config.record_episodes,
        names,
    )
    first = recorder.resume(learner.load_state, learner.state_keys) if resume else 1
    if resume:
        atomic_write_json(rundir.config, config_to_dict(config))
    try:
        desc = f"{config.models_label}/{config.env} {config.variant}"
        train(learner, recorder, first, config.episodes, config.eval_every, desc, progress)
    finally:
        env.close()
    return recorder.write_summary(
        {
            **names,
            "episodes": len(recorder.metrics),
            "evaluations": recorder.evaluation_scores(),
            "training_success_rate": recorder.training_success_rate(),
            "env_steps": recorder.env_steps(),
            "final_rho": {c.model.name: c.rho.tolist() for c in controllers} if switching else controllers[0].rho.tolist(),
            # The values a None in config.json resolved to (the task cost's), as this run used them.
            "beta_max": controller.beta_max,
            "mppi_temperature": controllers[0].settings.mppi.temperature,
            "timings": recorder.timings,
            "perception_checkpoint": str(checkpoints[0]),
            **({"switch_checkpoints": {c.model.name: str(k) for c, k in zip(controllers[1:], checkpoints[1:])}} if switching else {}),
        }
    )


def _check_first_image(ensemble: Ensemble, env: ComplexEnv, seed: int, checkpoint: Path) -> None:
    """Stop before the first episode if the ensemble's output on the env's first image is not finite: a broken
    ensemble would otherwise fail every episode and still "complete" the run."""
    obs, _ = env.reset(seed=seed)
    with torch.inference_mode():
        mu, var = ensemble.predict(torch.as_tensor(obs, dtype=torch.float32, device=ensemble.device).unsqueeze(0))
    if not (finite(mu) and finite(var)):
        raise RunError(
            f"the perception ensemble {checkpoint} gives non-finite output (μʸ={mu[0].tolist()}, σʸ²={var[0].tolist()}) "
            "on the environment's first image; retrain it (delete its cache entry, or pass another perception_checkpoint)"
        )
