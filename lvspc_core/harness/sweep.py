"""Sweeps: a grid of runs (tasks × variants × seeds) on a local process pool or a Ray cluster, restartable.

``lvspc sweep`` plans one run per grid point in ``OUT/<variant>/seed-<s>/`` (``OUT/<model>-<env>/<variant>/
seed-<s>/`` when the grid has several tasks), trains each distinct perception ensemble once in the parent
(runs whose perception settings agree share the cached checkpoint), then executes the runs:

* ``backend="local"``: a ``concurrent.futures`` process pool with the *spawn* context (no fork of a process
  holding torch threads), ``workers`` processes; nothing to install or start.
* ``backend="ray"``: each run is a ``ray.remote`` task; ``address`` goes to ``ray.init`` so the same command
  scales out to a cluster (optional extra ``lvspc-core[ray]``).

Re-running the same command is how a stopped sweep continues: a run whose saved state covers all its
episodes and whose ``summary.json`` is written is skipped, a run with a ``config.json`` is resumed from its
last checkpoint (its records rewritten from it), and a new one starts.
Each run holds a lock on its directory while it executes, so a worker orphaned by a killed parent and the
restarted sweep never write the same run at once. Several sweeps may share one ``OUT`` (say, a second one for
a slower variant): each run's status is checked again when it starts, so a run another sweep finished since
the plan is left alone and one it started is resumed (or reported busy while it runs).

Workers build their plugin registry with :func:`lvspc_core.contracts.registry.load_plugins` unless a
``registry_factory`` (``"module:function"``, importable in the worker) is given — the hook tests use.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import copy
import importlib
import json
import multiprocessing
import os
import re
import signal
import threading
import time
import traceback
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from lvspc_core.config import (
    RESUME_FREE_FIELDS,
    ConfigError,
    PresetName,
    PerceptionSource,
    RunConfig,
    config_to_dict,
    load_toml,
    resolve_config,
)
from lvspc_core.contracts.safe_io import append_file, own_folder
from lvspc_core.harness.faults import armed, write_point
from lvspc_core.harness.results import RunBusyError, RunDirectory, atomic_write_json, read_json

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.harness.baseline import BaselineRunConfig
from lvspc_core.variants import DEFAULT_SWEEP, VARIANT_NAMES

Backend = Literal["local", "ray"]
RAY_CLUSTER_ENV = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
SWEEP_FILE = "sweep.json"
#: A baseline's cell in the grid: its name, or its name + "-pretrained" (pre-trained on the task's model).
_BASELINE_VARIANT = re.compile(r"^[a-z][a-z0-9_]*(-pretrained)?$")


class SweepError(RuntimeError):
    """A sweep cannot be planned or continued; the message says why and what to do."""


def parse_seeds(text: str | int | Iterable[int]) -> tuple[int, ...]:
    """``"0-4"`` → (0, 1, 2, 3, 4); ``"0,3,7-8"`` → (0, 3, 7, 8); a list or one int is taken as is."""
    if type(text) is int:
        return (text,)
    if not isinstance(text, (str, list, tuple)):
        raise ConfigError(f"  seeds = {text!r}: give whole numbers, e.g. [0, 1, 2] or \"0-2\"")
    if not isinstance(text, str):
        seeds = tuple(text)
        if not all(type(s) is int for s in seeds):
            raise ConfigError(f"  seeds = {list(seeds)!r}: each seed is a whole number, e.g. [0, 1, 2] or \"0-2\"")
    else:
        seeds_list: list[int] = []
        for part in text.replace(" ", "").split(","):
            m = re.fullmatch(r"(\d+)(?:-(\d+))?", part)
            if not m:
                raise ConfigError(f"  seeds = {text!r}: expected e.g. '0-4' or '0,2,5-7'")
            lo, hi = int(m.group(1)), int(m.group(2) or m.group(1))
            if hi < lo:
                raise ConfigError(f"  seeds = {text!r}: range {part!r} runs backwards")
            seeds_list.extend(range(lo, hi + 1))
        seeds = tuple(seeds_list)
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ConfigError(f"  seeds = {text!r}: need distinct non-negative seeds")
    return seeds


class SweepSpec(BaseModel):
    """A sweep: the grid, the shared run settings, and how to execute it (stored in ``sweep.json``)."""

    model_config = ConfigDict(extra="forbid", frozen=True, strict=True)

    tasks: tuple[tuple[str, str], ...] = Field((("cartpole", "tether"),), description="(model, env) pairs")
    variants: tuple[str, ...] = Field(
        DEFAULT_SWEEP, min_length=1, description="LVSPC variants and installed baselines (curl, curl-pretrained, ...)"
    )
    seeds: tuple[int, ...] = Field((0, 1, 2, 3, 4), min_length=1)
    preset: PresetName = "quick"
    run: dict[str, Any] = Field(default_factory=dict, description="RunConfig values shared by every run")
    backend: Backend = "local"
    workers: int = Field(1, ge=1, description="runs executed at once (local pool)")
    address: str | None = Field(None, description="Ray cluster address for ray.init (None: start a local one)")
    threads_per_run: int | None = Field(None, ge=1, description="torch threads per run (None: cores / workers)")

    @field_validator("seeds", mode="before")
    @classmethod
    def _seeds(cls, value: Any) -> tuple[int, ...]:
        return parse_seeds(value)

    @field_validator("tasks", mode="before")
    @classmethod
    def _tasks(cls, value: Any) -> Any:
        if not isinstance(value, (list, tuple)):
            raise ValueError("tasks is a list of 'model/env' pairs, e.g. [\"cartpole/tether\"]")
        out = []
        for task in value:
            if isinstance(task, str):
                if task.count("/") != 1:
                    raise ValueError(f"task {task!r}: write it as 'model/env'")
                task = tuple(task.split("/"))
            if not isinstance(task, (list, tuple)):
                raise ValueError(f"task {task!r}: write it as 'model/env'")
            out.append(tuple(task))
        if len(set(out)) != len(out):
            raise ValueError("tasks must be distinct")
        return tuple(out)

    @field_validator("variants", mode="before")
    @classmethod
    def _listed(cls, value: Any) -> Any:
        """A TOML or JSON list is the tuple strict mode wants (only the container is converted)."""
        return tuple(value) if isinstance(value, list) else value

    @field_validator("variants")
    @classmethod
    def _distinct(cls, value: tuple[str, ...]) -> tuple[str, ...]:
        if len(set(value)) != len(value):
            raise ValueError("variants must be distinct")
        odd = [v for v in value if v not in VARIANT_NAMES and not _BASELINE_VARIANT.match(v)]
        if odd:
            raise ValueError(f"{odd}: a variant is one of {list(VARIANT_NAMES)} or a baseline's name (with '-pretrained')")
        return value

    @field_validator("run")
    @classmethod
    def _no_grid_keys(cls, value: dict[str, Any]) -> dict[str, Any]:
        clash = sorted({"model", "env", "variant", "seed", "preset"} & set(value))
        if clash:
            raise ValueError(f"{clash} are set by the sweep grid, not by [run]")
        return value


def _format_validation(err: ValidationError) -> str:
    lines = [f"  {'.'.join(str(p) for p in e['loc']) or '(sweep)'} = {e.get('input')!r}: {e['msg'].removeprefix('Value error, ')}" for e in err.errors()]
    return "invalid sweep:\n" + "\n".join(lines)


def load_sweep_file(path: str | Path) -> dict[str, Any]:
    """A TOML sweep file: ``[sweep]`` (grid and execution) and ``[run]`` (RunConfig values for every run).

    ``[sweep]`` may give ``model`` and ``env`` (one task) or ``tasks = ["cartpole/tether", ...]``.
    """
    data = load_toml(path)
    unknown = sorted(set(data) - {"sweep", "run"})
    if unknown:
        raise ConfigError(f"  {unknown} in {str(path)!r}: a sweep file has only [sweep] and [run] tables")
    out = dict(data.get("sweep", {}))
    if "run" in data:
        out["run"] = data["run"]
    return out


def make_spec(file: str | Path | None = None, registry: Any = None, **options: Any) -> SweepSpec:
    """Sweep file (if any) overlaid with command-line options (``None`` values ignored) → :class:`SweepSpec`.

    Variants that are not LVSPC's must be baselines of ``registry`` (default: the installed plugins).
    """
    data = load_sweep_file(file) if file is not None else {}
    given = {k: v for k, v in options.items() if v is not None}
    run_overrides = given.pop("run", None)
    if run_overrides:
        data["run"] = {**data.get("run", {}), **run_overrides}
    data.update(given)
    model, env = data.pop("model", None), data.pop("env", None)
    if model is not None or env is not None:
        if "tasks" in data and not (model and env):
            raise ConfigError("  give either tasks or both model and env")
        data["tasks"] = [(model or "cartpole", env or "tether")]
    try:
        spec = SweepSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(_format_validation(exc)) from None
    if _baseline_variants(spec):
        from lvspc_core.contracts.registry import load_plugins
        from lvspc_core.harness.baseline import split_variant

        installed = (registry or load_plugins(strict=False)).names("baseline")
        missing = [v for v in _baseline_variants(spec) if split_variant(v)[0] not in installed]
        if missing:
            raise ConfigError(
                f"  variants = {missing}: neither LVSPC variants {list(VARIANT_NAMES)} nor installed baselines "
                f"{installed or '(none: install lvspc-baselines)'}"
            )
    return spec


def _baseline_variants(spec: SweepSpec) -> list[str]:
    return [v for v in spec.variants if v not in VARIANT_NAMES]


# ----------------------------------------------------------------------------------------------- plan


@dataclass(frozen=True)
class PlannedRun:
    """One grid point: its resolved config and its run directory."""

    model: str
    env: str
    variant: str
    seed: int
    config: RunConfig | BaselineRunConfig
    out: Path

    @property
    def name(self) -> str:
        models = self.config.models_label if isinstance(self.config, RunConfig) else self.model
        return f"{models}/{self.env} {self.variant} seed {self.seed}"


def plan(spec: SweepSpec, out: Path, registry: Any = None) -> list[PlannedRun]:
    """Every run of the grid, in task → variant → seed order, each with its resolved config.

    A baseline's cell (``registry`` has it) runs ``lvspc baseline`` with the sweep's preset, the task's env (and
    model, pre-trained on with ``-pretrained`` under the sweep's ``cost``), and the ``[run]`` values the harness
    shares with LVSPC (episodes, eval_every, eval_tasks, max_steps, device); the rest of ``[run]`` configures LVSPC only.
    """
    runs = []
    for model, env in spec.tasks:
        base = Path(out) if len(spec.tasks) == 1 else Path(out) / f"{model}-{env}"
        for variant in spec.variants:
            for seed in spec.seeds:
                if variant in VARIANT_NAMES:
                    # A deep copy: resolving merges dotted keys into nested tables in place.
                    overrides = {**copy.deepcopy(spec.run), "model": model, "env": env, "variant": variant, "seed": seed}
                    config: RunConfig | BaselineRunConfig = resolve_config(preset=spec.preset, overrides=overrides)
                else:
                    config = _baseline_config(spec, registry, variant, model, env, seed)
                runs.append(PlannedRun(model, env, variant, seed, config, base / variant / f"seed-{seed}"))
    return runs


def _baseline_config(spec: SweepSpec, registry: Any, variant: str, model: str, env: str, seed: int) -> BaselineRunConfig:
    from lvspc_core.harness.baseline import HARNESS_KEYS, resolve_baseline_config, split_variant

    if registry is None:
        raise SweepError(f"variant {variant!r} is a baseline: planning it needs the plugin registry")
    algo, pretrained = split_variant(variant)
    return resolve_baseline_config(
        registry,
        algo=algo,
        env=env,
        model=model,
        pretrain_on=model if pretrained else None,
        pretrain_cost=spec.run.get("cost") if pretrained else None,  # pre-trains on the cost LVSPC plans with
        preset=spec.preset,
        seed=seed,
        device=spec.run.get("device", "auto"),
        overrides={k: v for k, v in spec.run.items() if k in HARNESS_KEYS},
    )


def run_status(run: PlannedRun) -> Literal["done", "partial", "new"]:
    """``done``: a saved state covering every episode, and the summary; ``partial``: a run directory to resume
    (a resume with no episode left rewrites the records from the state and writes the summary); ``new``: nothing yet.

    A directory whose stored config computes something else than the plan is an error: mixing the two would
    silently average different experiments.
    """
    rundir = RunDirectory(run.out)
    if not rundir.exists():
        return "new"
    from lvspc_core.harness.baseline import is_baseline_config, with_recorded_reward_mode

    stored = rundir.stored_config()
    stored = with_recorded_reward_mode(stored) if is_baseline_config(stored) else stored
    planned = config_to_dict(run.config)
    differ = sorted(k for k in set(stored) | set(planned) if k not in RESUME_FREE_FIELDS and stored.get(k) != planned.get(k))
    if differ:
        details = ", ".join(f"{k}: {stored.get(k)!r} (stored) vs {planned.get(k)!r} (sweep)" for k in differ)
        raise SweepError(
            f"{run.out} holds a run with another configuration ({details}); use another --out or remove that run"
        )
    # The state says how far the run got; the summary, written after the last state, says it was wrapped up.
    if rundir.summary.exists() and rundir.completed_episodes() >= run.config.episodes:
        read_json(rundir.summary)  # a damaged summary is an input error naming the file, not a finished run
        return "done"
    return "partial"


# ----------------------------------------------------------------------------------------------- workers


def _load_registry(registry_factory: str | None) -> Any:
    if registry_factory is None:
        from lvspc_core.contracts.registry import load_plugins

        return load_plugins()
    module, _, attr = registry_factory.partition(":")
    if not attr:
        raise SweepError(f"registry_factory {registry_factory!r}: write it as 'module:function'")
    return getattr(importlib.import_module(module), attr)()


#: The sweep process that started this pool worker (None outside a local pool, e.g. in a Ray worker).
_PARENT: int | None = None
_PARENT_POLL_S = 0.5


def _parent_gone() -> bool:
    return _PARENT is not None and os.getppid() != _PARENT


def _watch_parent(parent: int) -> None:
    """Pool-worker initializer: end this worker as soon as the sweep that started it is gone.

    A killed parent (SIGKILL, a lost login shell) runs no cleanup, and the executor has already queued runs
    to its workers: without this, a worker reparented to init keeps computing them, unseen. Polling
    ``getppid`` (reparenting changes it) works wherever the pool spawned its workers from, unlike
    PR_SET_PDEATHSIG, which fires when the spawning *thread* ends. The run's lock is released by the kernel
    and its last checkpoint is intact, so rerunning the sweep resumes it.
    """
    global _PARENT
    _PARENT = parent

    def watch() -> None:
        while not _parent_gone():
            time.sleep(_PARENT_POLL_S)
        os._exit(1)

    threading.Thread(target=watch, name="lvspc-parent-watch", daemon=True).start()


def execute_run(
    config: Mapping[str, Any],
    out: str,
    resume: bool,
    registry_factory: str | None = None,
    threads: int | None = None,
) -> dict[str, Any]:
    """Run (or resume) one run of a sweep in this process; module-level so a spawned worker can import it.

    The run's progress lines (episodes, evaluations) are appended to ``OUT/.../run.log``.
    """
    import torch

    from lvspc_core.harness.baseline import BaselineRunConfig, is_baseline_config, run_baseline
    from lvspc_core.harness.runner import run

    if _parent_gone():  # a queued run never starts once the sweep that queued it is gone
        os._exit(1)
    if threads is not None:
        torch.set_num_threads(threads)
    registry = _load_registry(registry_factory)
    RunDirectory(Path(out)).claim()
    with append_file(Path(out) / "run.log") as fh, contextlib.redirect_stdout(fh), contextlib.redirect_stderr(fh):
        print(f"--- {'resuming' if resume else 'starting'} (pid {os.getpid()}, {threads or torch.get_num_threads()} threads)")
        baseline = is_baseline_config(config)
        planned = (BaselineRunConfig if baseline else RunConfig).model_validate(dict(config))
        # Another sweep on the same --out may have finished or started this run since it was planned.
        now = run_status(PlannedRun(planned.model or "", planned.env, planned.variant, planned.seed, planned, Path(out)))
        if now == "done":
            print("--- finished by another process since it was planned: nothing to do")
            return json.loads(RunDirectory(Path(out)).summary.read_text())
        resume = resume or now == "partial"
        # A resumed run keeps its stored configuration except where the sweep may differ (run_status checked
        # the rest): a perception_checkpoint or device given now is the one used.
        free = {k: v for k, v in config_to_dict(planned).items() if k in RESUME_FREE_FIELDS} if resume else None
        entry = run_baseline if baseline else run
        return entry(planned, Path(out), registry, resume=resume, progress=True, resume_overrides=free)  # type: ignore[operator, arg-type]


def prepare_perception(runs: Sequence[PlannedRun], registry: Any, log: Callable[[str], None]) -> None:
    """Train (or find cached) every distinct ensemble the runs need, once, before any run starts."""
    from lvspc_core.devices import resolve_device
    from lvspc_core.harness.runner import ensure_perception, perception_key

    seen: set[tuple[str, PerceptionSource]] = set()
    for r in runs:
        if not isinstance(r.config, RunConfig):  # a baseline learns from pixels: no ensemble to train
            continue
        pairing = registry.pairing(r.model, r.env)
        source = PerceptionSource.of(r.config)
        key = (perception_key(pairing, source.settings, source.seed), source)
        if key in seen:
            continue
        seen.add(key)
        ensure_perception(pairing, source, resolve_device(r.config.device), progress=True, log=log)


@dataclass
class RunOutcome:
    """What happened to one planned run in this invocation of the sweep."""

    run: PlannedRun
    status: Literal["skipped", "done", "failed", "busy", "interrupted"]
    error: str | None = None
    summary: dict[str, Any] | None = None
    wall_s: float = 0.0


@dataclass
class SweepResult:
    out: Path
    outcomes: list[RunOutcome] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return all(o.status in ("skipped", "done") for o in self.outcomes)


def _write_sweep_file(out: Path, spec: SweepSpec, runs: Sequence[PlannedRun], outcomes: Mapping[Path, RunOutcome]) -> None:
    rows = []
    for r in runs:
        o = outcomes.get(r.out)
        rows.append(
            {
                "model": r.model,
                "env": r.env,
                "variant": r.variant,
                "seed": r.seed,
                "dir": r.out.relative_to(out).as_posix(),
                "status": o.status if o else "pending",
                "error": o.error if o else None,
            }
        )
    atomic_write_json(out / SWEEP_FILE, {"spec": spec.model_dump(mode="json"), "runs": rows})
    write_point("sweep")


def _describe(o: RunOutcome) -> str:
    if o.status == "skipped":
        return f"{o.run.name}: already finished"
    if o.status == "done" and o.summary:
        evals = o.summary.get("evaluations") or [{}]
        rate = evals[-1].get("success_rate", float("nan"))
        return f"{o.run.name}: done in {o.wall_s / 60:.1f} min, final success {rate:.0%}"
    return f"{o.run.name}: {o.status}" + (f" — {o.error.strip().splitlines()[-1]}" if o.error else "")


def run_sweep(
    spec: SweepSpec,
    out: str | Path,
    registry_factory: str | None = None,
    log: Callable[[str], None] = print,
) -> SweepResult:
    """Plan, prepare perception, execute what is not finished; returns one outcome per planned run.

    Ctrl-C or SIGTERM stops the sweep (running workers are stopped; their last episode checkpoints stay valid)
    and raises ``KeyboardInterrupt`` after ``sweep.json`` records what finished. Run the same command to continue.
    """
    out = Path(out)
    armed()  # a malformed LVSPC_FAULT is refused before anything is written
    own_folder(out, "sweep", made_before_marker=(SWEEP_FILE,))
    registry = _load_registry(registry_factory) if _baseline_variants(spec) else None
    runs = plan(spec, out, registry)
    statuses = {r.out: run_status(r) for r in runs}
    outcomes: dict[Path, RunOutcome] = {
        r.out: RunOutcome(r, "skipped") for r in runs if statuses[r.out] == "done"
    }
    _write_sweep_file(out, spec, runs, outcomes)
    todo = [r for r in runs if statuses[r.out] != "done"]
    log(f"sweep {out}: {len(runs)} runs, {len(runs) - len(todo)} finished, {len(todo)} to run on {spec.backend}")
    if todo:
        prepare_perception(todo, registry or _load_registry(registry_factory), log)
        execute = _execute_ray if spec.backend == "ray" else _execute_local
        try:
            with _sigterm_as_interrupt():
                for outcome in execute(spec, todo, statuses, registry_factory):
                    outcomes[outcome.run.out] = outcome
                    _write_sweep_file(out, spec, runs, outcomes)
                    log(f"[{len(outcomes)}/{len(runs)}] {_describe(outcome)}")
        except KeyboardInterrupt:
            for r in todo:
                outcomes.setdefault(r.out, RunOutcome(r, "interrupted"))
            _write_sweep_file(out, spec, runs, outcomes)
            log(f"sweep interrupted: run the same command again to continue ({out / SWEEP_FILE})")
            raise
    return SweepResult(out, [outcomes[r.out] for r in runs])


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM (``kill``, a batch scheduler's stop) ends the sweep the way Ctrl-C does: the unfinished runs
    are recorded as interrupted and the workers are stopped, instead of the parent dying alone."""
    if threading.current_thread() is not threading.main_thread():
        yield  # signal handlers can only be set from the main thread
        return

    def interrupt(signum: int, frame: Any) -> None:
        raise KeyboardInterrupt(f"signal {signum}")

    previous = signal.signal(signal.SIGTERM, interrupt)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _threads(spec: SweepSpec) -> int:
    if spec.threads_per_run is not None:
        return spec.threads_per_run
    return max(1, (os.cpu_count() or 1) // spec.workers)


def _failure(run: PlannedRun, exc: BaseException, started: float) -> RunOutcome:
    status: Literal["failed", "busy"] = "busy" if isinstance(exc, RunBusyError) else "failed"
    text = "".join(traceback.format_exception(exc)) if status == "failed" else str(exc)
    return RunOutcome(run, status, error=text, wall_s=time.perf_counter() - started)


def _execute_local(spec: SweepSpec, todo: Sequence[PlannedRun], statuses: Mapping[Path, str], registry_factory: str | None) -> Iterable[RunOutcome]:
    context = multiprocessing.get_context("spawn")
    threads = _threads(spec)
    pool = cf.ProcessPoolExecutor(
        max_workers=spec.workers, mp_context=context, initializer=_watch_parent, initargs=(os.getpid(),)
    )
    started: dict[cf.Future[dict[str, Any]], tuple[PlannedRun, float]] = {}
    try:
        for r in todo:
            fut = pool.submit(execute_run, config_to_dict(r.config), str(r.out), statuses[r.out] == "partial", registry_factory, threads)
            started[fut] = (r, time.perf_counter())
        for fut in cf.as_completed(started):
            r, t0 = started[fut]
            try:
                summary = fut.result()
            except Exception as exc:  # one failed run must not stop the others; its traceback is recorded
                yield _failure(r, exc, t0)
            else:
                yield RunOutcome(r, "done", summary=summary, wall_s=time.perf_counter() - t0)
    except BaseException:
        # Stop the running runs too (they resume from their last episode checkpoint): left alone, a worker
        # whose parent was stopped keeps computing its run, unseen, until it ends.
        for process in list((getattr(pool, "_processes", None) or {}).values()):
            process.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _init_loopback_ray(ray: Any) -> None:
    """Start a local Ray instance whose services listen on 127.0.0.1 only (Ray's default is every interface,
    and anyone who reaches its ports can run code in it). A real cluster is started by its owner and joined
    with ``--address``.

    Ray picks its node address as it would on macOS/Windows (the loopback one) when
    ``RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER=0``; the variable is read at ``import ray``, so the derived constant is
    set too (and both restored after the start: the node keeps the address it started with)."""
    from ray._private import ray_constants

    before = (os.environ.get(RAY_CLUSTER_ENV), ray_constants.ENABLE_RAY_CLUSTER)
    os.environ[RAY_CLUSTER_ENV], ray_constants.ENABLE_RAY_CLUSTER = "0", False
    try:
        ray.init(log_to_driver=True, include_dashboard=False)
    finally:
        if before[0] is None:
            os.environ.pop(RAY_CLUSTER_ENV, None)
        else:
            os.environ[RAY_CLUSTER_ENV] = before[0]
        ray_constants.ENABLE_RAY_CLUSTER = before[1]


def _execute_ray(spec: SweepSpec, todo: Sequence[PlannedRun], statuses: Mapping[Path, str], registry_factory: str | None) -> Iterable[RunOutcome]:
    try:
        import ray
    except ImportError as exc:
        raise SweepError('the ray backend needs Ray: pip install "lvspc-core[ray]"') from exc
    if not ray.is_initialized():
        if spec.address:
            ray.init(address=spec.address, log_to_driver=True)
        else:
            _init_loopback_ray(ray)
    threads = spec.threads_per_run or 1
    task = ray.remote(num_cpus=threads, max_retries=0)(execute_run)
    refs = {}
    for r in todo:
        ref = task.remote(config_to_dict(r.config), str(r.out), statuses[r.out] == "partial", registry_factory, threads)
        refs[ref] = (r, time.perf_counter())
    pending = list(refs)
    try:
        while pending:
            ready, pending = ray.wait(pending, num_returns=1)
            r, t0 = refs[ready[0]]
            try:
                summary = ray.get(ready[0])
            except Exception as exc:  # RayTaskError wraps the run's own exception
                cause = getattr(exc, "cause", None)
                yield _failure(r, cause if isinstance(cause, BaseException) else exc, t0)
            else:
                yield RunOutcome(r, "done", summary=summary, wall_s=time.perf_counter() - t0)
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
