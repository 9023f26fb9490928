"""The ``lvspc`` command: list and check plugins, collect data, train perception, run LVSPC, report.

Every subcommand imports its heavy machinery inside its function, so ``lvspc --help`` and ``lvspc plugins``
stay quick and a broken stage cannot break the others. Exit codes: 0 success, 1 a check or strict-mode
failure (or an internal error), 2 a usage, configuration or file error (unknown name, invalid value, a corrupt
or unsafe file, an unwritable directory, a missing device), 141 when stdout is closed early (``| head``).
Every failure is one line on stderr naming the file or option and the remedy; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from lvspc_core import __version__
from lvspc_core.variants import VARIANT_NAMES

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130


class UsageError(Exception):
    """A bad command line or configuration: printed without a traceback, exit status 2."""


# --------------------------------------------------------------------------------------------- helpers


def _registry(strict: bool = False) -> Any:
    from lvspc_core.contracts.registry import load_plugins

    return load_plugins(strict=strict or None)


def _parse_value(text: str) -> Any:
    """``--set`` values are JSON when they parse (numbers, booleans, lists), else plain strings."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text
    except ValueError as exc:  # e.g. an int of more digits than Python converts (sys.get_int_max_str_digits)
        raise UsageError(f"--set value {text[:20]!r}… ({len(text)} characters) is too long a number; give a shorter one") from None


def parse_overrides(pairs: Sequence[str]) -> dict[str, Any]:
    """``["mppi.samples=100", "variant=no-gp"]`` → ``{"mppi.samples": 100, "variant": "no-gp"}``."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise UsageError(f"--set expects key=value (dotted keys allowed, e.g. mppi.samples=100), got {pair!r}")
        out[key.strip()] = _parse_value(value)
    return out


def config_from_args(args: argparse.Namespace) -> Any:
    """Preset → ``--config`` TOML → the explicit options → ``--set`` overrides, validated."""
    from lvspc_core.config import ConfigError, resolve_config

    overrides: dict[str, Any] = {
        key: getattr(args, key, None)
        for key in ("model", "env", "cost", "variant", "preset", "episodes", "seed", "device", "dtype")
    }
    overrides.update(parse_overrides(args.set or []))
    try:
        return resolve_config(preset=args.preset, file=args.config, overrides=overrides)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None


def _lookup(call: Callable[[], Any]) -> Any:
    from lvspc_core.contracts.registry import LookupFailed

    try:
        return call()
    except LookupFailed as exc:
        raise UsageError(str(exc)) from None


# --------------------------------------------------------------------------------------------- plugins


def cmd_plugins(args: argparse.Namespace) -> int:
    from lvspc_core.contracts.registry import load_plugins, strict_from_env

    strict = args.strict or strict_from_env()
    registry = load_plugins(strict=False)
    components = [
        {
            "name": comp.key if comp.kind == "cost" else comp.name,
            "id": comp.key,  # an env's versioned id (tether-v2): one entry per installed version
            "env_version": comp.spec.version if comp.kind == "env" else None,
            "kind": comp.kind,
            "distribution": comp.provider.distribution,
            "version": comp.provider.version,
            "plugin": comp.provider.plugin,
            "description": getattr(comp.spec, "description", ""),
        }
        for table in registry.components.values()
        for comp in sorted(table.values(), key=lambda c: (c.name, getattr(c.spec, "version", 0)))
    ]
    failures = [
        {
            "plugin": f.provider.plugin,
            "distribution": f.provider.distribution,
            "version": f.provider.version,
            "entry_point": f.provider.entry_point,
            "error": f.error,
        }
        for f in registry.failures
    ]
    collisions = [
        {"kind": kind, "name": key, "distributions": [c.provider.distribution for c in rivals], "chosen": registry.prefer.get(key)}
        for (kind, key), rivals in registry.collisions.items()
    ]
    if args.json:
        print(json.dumps({"components": components, "failures": failures, "collisions": collisions}, indent=2))
    else:
        _print_table(components, failures)
        for c in collisions:
            chosen = f"; {c['chosen']} chosen" if c["chosen"] else f"; choose one with LVSPC_PREFER={c['name']}=DISTRIBUTION"
            print(f"{c['kind']} {c['name']!r} is provided by {' and '.join(c['distributions'])}{chosen}")
    return EXIT_FAILED if strict and (failures or collisions) else EXIT_OK


def _print_table(components: list[dict[str, Any]], failures: list[dict[str, Any]]) -> None:
    columns = ("name", "kind", "distribution", "version")
    rows = [[str(c["id"] if col == "name" else c[col]) for col in columns] for c in components]
    widths = [max([len(col), *(len(r[i]) for r in rows)]) for i, col in enumerate(columns)]
    print("  ".join(col.upper().ljust(w) for col, w in zip(columns, widths)).rstrip())
    for row in rows:
        print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
    if not rows:
        print("(no components installed)")
    if failures:
        print(f"\n{len(failures)} plugin(s) failed to load:")
        for f in failures:
            print(f"  {f['plugin']} from {f['distribution']} {f['version']} ({f['entry_point']}): {f['error']}")


# --------------------------------------------------------------------------------------------- check


def cmd_check(args: argparse.Namespace) -> int:
    from lvspc_core.testing.selection import check_registry

    registry = _registry(args.strict)
    xfail = dict(_split_xfail(item) for item in args.xfail or [])
    if bool(args.names) == args.all:
        raise UsageError("name the components to check, or pass --all (and no names)")
    names = None if args.all else args.names
    if args.all:  # named components are refused on lookup; --all visits every one
        _lookup(registry.check_collisions)
    results = _lookup(lambda: check_registry(registry, names, xfail=xfail, select=args.select))
    for result in results:
        print(result.line(), flush=True)
        if args.verbose and result.details:
            print(result.details)
    failed = [r for r in results if r.failed]
    counts = {s: sum(r.status == s for r in results) for s in ("PASS", "FAIL", "XFAIL", "XPASS")}
    print(", ".join(f"{n} {s.lower()}" for s, n in counts.items() if n) or "no checks selected")
    if failed:
        print("failed: " + ", ".join(r.id for r in failed))
    return EXIT_FAILED if failed else EXIT_OK


def _split_xfail(item: str) -> tuple[str, str]:
    key, _, reason = item.partition("=")
    return key.strip(), reason.strip() or "declared on the command line"


# --------------------------------------------------------------------------------------------- pipeline


def _out(args: argparse.Namespace, config: Any, default: str) -> Path:
    if args.out:
        return Path(args.out)
    return Path("runs") / default.format(c=config)


def _model_and_renderer(args: argparse.Namespace) -> tuple[Any, Any, Any]:
    """The configuration, the simple model, and its renderer for the env's camera (what collect/train need)."""
    config = config_from_args(args)
    registry = _registry()
    model = _lookup(lambda: registry.model(config.model))
    renderer = _lookup(lambda: registry.renderer_for(config.model, config.env))
    return config, model, renderer


def _collect(args: argparse.Namespace, config: Any, model: Any, renderer: Any, out: Path) -> Path:
    from lvspc_core.contracts.safe_io import own_folder
    from lvspc_core.perception.data import MANIFEST, collect_dataset

    own_folder(out, "dataset", made_before_marker=(MANIFEST,))
    return collect_dataset(model, renderer, config.perception, out, config.seed, progress=not args.no_progress)


def cmd_collect(args: argparse.Namespace) -> int:
    config, model, renderer = _model_and_renderer(args)
    out = _out(args, config, "data_{c.model}_{c.env}_{c.preset}_seed{c.seed}")
    path = _collect(args, config, model, renderer, out)
    print(f"dataset: {path}")
    return EXIT_OK


def cmd_train(args: argparse.Namespace) -> int:
    config, model, renderer = _model_and_renderer(args)
    from lvspc_core.contracts.safe_io import own_folder
    from lvspc_core.devices import resolve_device
    from lvspc_core.perception.training import CHECKPOINT, train_ensemble

    out = _out(args, config, "perception_{c.model}_{c.env}_{c.preset}_seed{c.seed}")
    own_folder(out, "ensemble", made_before_marker=(CHECKPOINT,))
    if (out / CHECKPOINT).exists() and not args.force:
        raise UsageError(f"{out / CHECKPOINT} exists: pass --force to replace it, or choose another --out")
    data = Path(args.data) if args.data else _collect(args, config, model, renderer, out / "data")
    try:
        device = resolve_device(config.device)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    path = train_ensemble(data, model, renderer.image_spec, config.perception, out, config.seed, device, progress=not args.no_progress)
    print(f"ensemble: {path}")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from lvspc_core.harness import runner

    overrides: dict[str, Any] | None = None
    if args.resume:
        from lvspc_core.config import ConfigError, load_toml, resolve_config

        out, config = Path(args.resume), resolve_config()  # the runner reloads the stored configuration
        # Options given with --resume are checked against the stored run (never silently dropped).
        given = {k: getattr(args, k) for k in ("model", "env", "cost", "variant", "preset", "episodes", "seed", "device", "dtype")}
        try:
            from_file = load_toml(args.config) if args.config else {}
        except ConfigError as exc:
            raise UsageError(str(exc)) from None
        overrides = {**from_file, **{k: v for k, v in given.items() if v is not None}, **parse_overrides(args.set or [])}
        registry = _registry()
    else:
        config = config_from_args(args)
        registry = _registry()
        selection = None
        if config.model == AUTO_MODEL:
            config, selection = _choose_model(args, config, registry)
        _lookup(lambda: registry.pairing(config.model, config.env, config.cost))
        for name, _ in config.switch_entries:
            _lookup(lambda: registry.pairing(name, config.env, None))  # noqa: B023 (called at once)
        from lvspc_core.harness.preflight import PreflightError, preflight

        try:  # the contract checks of everything the run wires, before any data or training
            preflight(registry, config)
        except PreflightError as exc:
            raise UsageError(str(exc)) from None
        out = _out(args, config, "{c.model}_{c.env}_{c.variant}_{c.preset}_seed{c.seed}")
        if selection is not None:
            from lvspc_core.harness.model_ranking import write

            write(selection, out / AUTO_SELECTION)
    from lvspc_core.harness.results import RunBusyError

    try:
        summary = runner.run(
            config, out, registry, resume=bool(args.resume), progress=not args.no_progress, resume_overrides=overrides
        )
    except (runner.RunError, RunBusyError) as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(summary, indent=2, default=str))
    print(f"run directory: {out}")
    return EXIT_OK


#: ``lvspc run --model auto``: the model ``lvspc select`` ranks first, its ranking kept in OUT/selection/.
AUTO_MODEL = "auto"
AUTO_SELECTION = "selection"


def _choose_model(args: argparse.Namespace, config: Any, registry: Any) -> tuple[Any, Any]:
    """The configuration with the model ``lvspc select --env E`` ranks first (its defaults: 200 random steps at
    the run's seed, every paired model with its cached ensemble), and the selection."""
    from lvspc_core.harness.model_ranking import SelectionError, select, table

    if config.perception_checkpoint or config.switch_models:
        raise UsageError("--model auto ranks every paired model with its cached ensemble: drop perception_checkpoint and switch_models, or name the model")
    say = (lambda _: None) if args.no_progress else (lambda msg: print(msg, file=sys.stderr))
    try:
        selection = select(registry, config, config.env, seed=config.seed, progress=not args.no_progress, say=say)
    except SelectionError as exc:
        raise UsageError(str(exc)) from None
    say(table(selection))
    chosen = selection.ranking[0].model
    say(f"--model auto: running {chosen}, ranked first by `lvspc select --env {config.env}`")
    return config.model_copy(update={"model": chosen}), selection


def cmd_baseline(args: argparse.Namespace) -> int:
    from lvspc_core.config import config_to_dict
    from lvspc_core.harness.baseline import (
        BASELINE_RESUME_EXTENDS,
        BASELINE_RESUME_FREE_FIELDS,
        resolve_baseline_config,
        run_baseline,
        with_recorded_reward_mode,
    )

    registry = _registry()
    planned = None
    if args.algo or not args.resume:
        if not (args.algo and args.env):
            raise UsageError("name the baseline and the env: --algo NAME --env ENV (`lvspc plugins` lists both)")
        planned = resolve_baseline_config(
            registry,
            algo=args.algo,
            env=args.env,
            model=args.model,
            pretrain_on=args.pretrain_on,
            pretrain_cost=args.pretrain_cost,
            preset=args.preset or "quick",
            seed=args.seed if args.seed is not None else 0,
            device=args.device or "auto",
            overrides={**parse_overrides(args.set or []), **({"episodes": args.episodes} if args.episodes is not None else {}), **({"pretrain_episodes": args.pretrain_episodes} if args.pretrain_episodes is not None else {})},
        )
    out = Path(args.out) if args.out else Path("runs") / f"baseline_{planned.variant}_{planned.env}_{planned.preset}_seed{planned.seed}"  # type: ignore[union-attr]
    overrides = None
    if args.resume:
        if not args.out:
            raise UsageError("--resume continues the run in --out DIR: give --out")
        kept = BASELINE_RESUME_FREE_FIELDS | BASELINE_RESUME_EXTENDS
        if planned is not None and (out / "config.json").exists():  # the options given must be the stored run's
            stored = with_recorded_reward_mode(json.loads((out / "config.json").read_text()))
            wanted = config_to_dict(planned)
            differ = sorted(k for k in set(stored) | set(wanted) if k not in kept and stored.get(k) != wanted.get(k))
            if differ:
                details = ", ".join(f"{k}: {stored.get(k)!r} (stored) vs {wanted.get(k)!r} (given)" for k in differ)
                raise UsageError(f"{out} holds another baseline run ({details}); drop those options or choose another --out")
        elif planned is None:  # nothing to check them against: options that would change the run are refused, not dropped
            given = [f"--{k.replace('_', '-')}" for k in ("set", "seed", "preset", "pretrain_on", "pretrain_cost", "pretrain_episodes", "model") if getattr(args, k) not in (None, [])]
            if given:
                raise UsageError(f"--resume keeps the stored run's configuration: drop {', '.join(given)} (only --episodes, to extend it, and --device may change)")
        overrides = {**({"device": args.device} if args.device else {}), **({"episodes": args.episodes} if args.episodes is not None else {})} or None
    summary = run_baseline(planned, out, registry, resume=args.resume, progress=not args.no_progress, resume_overrides=overrides)
    print(json.dumps(summary, indent=2, default=str))
    print(f"run directory: {out}")
    return EXIT_OK


def cmd_sweep(args: argparse.Namespace) -> int:
    from lvspc_core.config import ConfigError
    from lvspc_core.harness.sweep import SweepError, make_spec, run_sweep

    run_values = parse_overrides(args.set or [])
    if args.episodes is not None:
        run_values["episodes"] = args.episodes
    if args.cost is not None:
        run_values["cost"] = args.cost
    try:
        spec = make_spec(
            args.file,
            model=args.model,
            env=args.env,
            variants=args.variants.split(",") if args.variants else None,
            seeds=args.seeds,
            preset=args.preset,
            backend=args.backend,
            workers=args.workers,
            address=args.address,
            run=run_values or None,
        )
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    out = Path(args.out or f"sweep_{'_'.join(f'{m}-{e}' for m, e in spec.tasks)}_{spec.preset}")
    from lvspc_core.contracts.registry import LookupFailed

    try:
        result = run_sweep(spec, out)
    except (SweepError, LookupFailed) as exc:
        raise UsageError(str(exc)) from None
    except KeyboardInterrupt:
        print(f"lvspc sweep: interrupted; run the same command to continue {out}", file=sys.stderr)
        return 130
    if args.report:
        from lvspc_core.harness.report import report

        print(f"report: {report(out).markdown}")
    failed = [o for o in result.outcomes if o.status not in ("done", "skipped")]
    for o in failed:
        print(f"lvspc sweep: {o.run.name} {o.status}: {(o.error or '').strip().splitlines()[-1:]}", file=sys.stderr)
    print(f"sweep directory: {out}")
    return EXIT_FAILED if failed else EXIT_OK


def cmd_report(args: argparse.Namespace) -> int:
    from lvspc_core.harness.report import PublishedReturn, ReportError, report

    episodes = [int(e) for e in args.episodes.split(",")] if args.episodes else None
    try:
        published = [PublishedReturn.parse(text) for text in args.published]
        files = report(Path(args.path), video=not args.no_video, episodes=episodes, fps=args.fps, published=published)
    except ReportError as exc:
        raise UsageError(str(exc)) from None
    print(f"report: {files.markdown}")
    print(f"figure: {files.plot}")
    if files.returns_plot:
        print(f"figure: {files.returns_plot}")
    for v in files.videos:
        print(f"video:  {v}")
    return EXIT_OK


# --------------------------------------------------------------------------------------------- config


def cmd_config(args: argparse.Namespace) -> int:
    from lvspc_core.config import config_to_dict
    from lvspc_core.harness.settings_doc import config_toml, settings_markdown

    if args.markdown:
        if args.json or args.preset or args.config or args.set:
            raise UsageError("--markdown prints the reference of every setting: drop --json, --preset, --config and --set")
        print(settings_markdown(), end="")
        return EXIT_OK
    config = config_from_args(args)
    print(json.dumps(config_to_dict(config), indent=2) if args.json else config_toml(config).rstrip("\n"))
    return EXIT_OK


# --------------------------------------------------------------------------------------------- cache


def _size(n: int) -> str:
    return f"{n / 1e6:.1f} MB" if n >= 100_000 else f"{n / 1e3:.1f} kB"


def cmd_cache(args: argparse.Namespace) -> int:
    from lvspc_core.contracts.safe_io import LockHeld
    from lvspc_core.perception.cache import default_cache_dir, list_entries, remove_entry

    cache = Path(args.cache_dir) if args.cache_dir else default_cache_dir()
    entries = list_entries(cache)
    if args.action == "list":
        if args.key is not None:
            raise UsageError("`lvspc cache list` takes no KEY (`lvspc cache clear KEY` removes one entry)")
        rows = [[e.key, e.model, e.env, _size(e.size_bytes), "ready" if e.ready else "not ready", e.created] for e in entries]
        header = ["KEY", "MODEL", "ENV", "SIZE", "STATE", "CREATED"]
        widths = [max(len(r[i]) for r in [header, *rows]) for i in range(len(header))]
        for row in [header, *rows]:
            print("  ".join(cell.ljust(w) for cell, w in zip(row, widths)).rstrip())
        if not rows:
            print(f"(no entries in {cache / 'perception'})")
        return EXIT_OK
    if args.key is not None:
        entries = [e for e in entries if args.key in (e.key, e.path.name)]
        if not entries:
            raise UsageError(f"no cache entry {args.key!r} in {cache / 'perception'}; `lvspc cache list` shows the keys")
    busy = 0
    for e in entries:
        try:
            remove_entry(e)
        except LockHeld as held:
            busy += 1
            print(f"lvspc cache: kept {e.path}: it is being trained by {held.holder or 'another process'}", file=sys.stderr)
            continue
        print(f"removed {e.path} ({_size(e.size_bytes)})")
    if not entries:
        print(f"(no entries in {cache / 'perception'})")
    return EXIT_FAILED if busy else EXIT_OK


# --------------------------------------------------------------------------------------------- diagnose


def cmd_diagnose(args: argparse.Namespace) -> int:
    from lvspc_core import diagnostics
    from lvspc_core.diagnostics._load import RunLoadError

    if args.list or not args.name:
        for name in diagnostics.names():
            print(f"{name}  {diagnostics.load(name).DESCRIPTION}")
        return EXIT_OK
    try:
        module = diagnostics.load(args.name)
    except LookupError as exc:
        raise UsageError(str(exc)) from None
    parser = argparse.ArgumentParser(prog=f"lvspc diagnose {args.name}", description=module.DESCRIPTION)
    module.add_arguments(parser)
    try:
        return int(module.run(parser.parse_args(args.arguments)))
    except RunLoadError as exc:
        raise UsageError(str(exc)) from None


# --------------------------------------------------------------------------------------------- select


def cmd_select(args: argparse.Namespace) -> int:
    """Rank the installed simple models for --env (lvspc_core/harness/model_ranking.py says how)."""
    from lvspc_core.harness.model_ranking import SelectionError, select, table, write

    config = config_from_args(args)
    models = [m.strip() for m in args.models.split(",") if m.strip()] if args.models else None
    checkpoints = dict(_split_pair(item, "--checkpoint", "MODEL=PATH") for item in args.checkpoint or [])
    if config.perception_checkpoint and (models is None or len(models) != 1):
        raise UsageError("--set perception_checkpoint names one ensemble: with several models give --checkpoint MODEL=PATH per model")
    out = Path(args.out or f"runs/select_{args.env}")
    try:
        selection = select(
            _registry(), config, args.env, models, steps=args.steps, seed=config.seed, checkpoints=checkpoints, out=out,
            progress=not args.no_progress, say=(lambda _: None) if args.no_progress else (lambda msg: print(msg, file=sys.stderr)),
        )
    except SelectionError as exc:
        raise UsageError(str(exc)) from None
    print(table(selection))
    paths = write(selection, out)
    print(f"ranking: {paths[0]}, figure: {paths[1]}")
    return EXIT_OK


def _split_pair(item: str, option: str, shape: str) -> tuple[str, str]:
    key, sep, value = item.partition("=")
    if not (sep and key.strip() and value.strip()):
        raise UsageError(f"{option} expects {shape}, got {item!r}")
    return key.strip(), value.strip()


# --------------------------------------------------------------------------------------------- parser


def _add_run_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("configuration (preset → --config → options → --set)")
    g.add_argument("--model", help="simple model name (see `lvspc plugins`; `lvspc run` also takes auto: the model `lvspc select --env E` ranks first)")
    g.add_argument("--env", help="complex environment name")
    g.add_argument("--cost", metavar="NAME", help="task cost of the env and model, e.g. cartpole_paper (default: the model's own; see `lvspc plugins`)")
    g.add_argument("--variant", choices=VARIANT_NAMES, help="LVSPC variant (docs/experiments.md: what each learns)")
    g.add_argument("--preset", choices=("paper", "quick", "smoke"), help="base configuration (default: quick)")
    g.add_argument("--episodes", type=int, help="training episodes")
    g.add_argument("--seed", type=int, help="random seed")
    g.add_argument("--device", choices=("cpu", "cuda", "auto"), help="torch device (auto: CUDA if available)")
    g.add_argument("--dtype", choices=("float32", "float64"), help="torch dtype of the online loop")
    g.add_argument("--config", metavar="FILE", help="TOML file with configuration values")
    g.add_argument("--set", metavar="KEY=VALUE", action="append", help="override, e.g. mppi.samples=100 (repeatable; JSON values)")
    g.add_argument("--out", metavar="DIR", help="output directory")
    g.add_argument("--no-progress", action="store_true", help="no progress bars or per-episode lines (logs, CI)")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="lvspc",
        description="Learned Visual Similarity Predictive Control: control complex systems from images with simple models.",
    )
    parser.add_argument("--version", action="version", version=f"lvspc {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("plugins", help="list installed plugins and their components", description="List every installed component (name, kind, distribution, version; an env once per version, by its versioned id, e.g. tether-v2) and every plugin that failed to load.")
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--strict", action="store_true", help="exit 1 if a plugin failed to load (also: LVSPC_STRICT_PLUGINS=1)")
    p.set_defaults(func=cmd_plugins)

    p = sub.add_parser("check", help="run the contract suite on installed components", description="Run the contract checks on the named components (a model, renderer, env, or cost env/model); a model and env named together are also checked as a pair (with several of each, only the pairs that have a cost). Exit 1 if any check fails.")
    p.add_argument("names", nargs="*", metavar="NAME", help="component names, e.g. cartpole tether")
    p.add_argument("--all", action="store_true", help="every installed component, and every (env, model) pair that has a cost")
    p.add_argument("-k", "--select", help="only checks whose name contains this text")
    p.add_argument("--xfail", metavar="ID=REASON", action="append", help="declare an expected failure (check name or id)")
    p.add_argument("--strict", action="store_true", help="a plugin that fails to load is an error")
    p.add_argument("-v", "--verbose", action="store_true", help="print the traceback of each failure")
    p.set_defaults(func=cmd_check)

    p = sub.add_parser("collect", help="roll out the simple model and render a training dataset", description="Offline data: simple-model rollouts with random actions, rendered with domain randomization by the renderer paired with --env.")
    _add_run_options(p)
    p.set_defaults(func=cmd_collect)

    p = sub.add_parser("train", help="train the perception ensemble (collects data first unless --data)", description="Train the probabilistic CNN ensemble image → (μʸ, σʸ) on a collected dataset.")
    _add_run_options(p)
    p.add_argument("--data", metavar="DIR", help="an existing dataset directory (default: collect into OUT/data)")
    p.add_argument("--force", action="store_true", help="replace the ensemble already in --out")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("run", help="run LVSPC episodes (Algorithm 1) and write a run directory", description="Run LVSPC on --env with --model: perception, GP-UKF, MPPI, system identification and the GP after each episode.")
    _add_run_options(p)
    p.add_argument("--resume", metavar="DIR", help="continue the run stored in DIR (its configuration is reused)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("baseline", help="train an RL baseline (e.g. curl, planet) on an env; writes a run directory like `run`", description="Train the baseline --algo on --env through the Gymnasium bridge, evaluated on the env's test tasks every eval_every episodes like `lvspc run`, into the same run directory layout (report and sweep read both). Rerun with --resume after a stop.")
    p.add_argument("--algo", help="baseline name (`lvspc plugins` lists the installed ones)")
    p.add_argument("--env", help="complex environment name")
    p.add_argument("--model", help="the simple model paired with --env (default: the env's only paired model)")
    p.add_argument("--pretrain-on", metavar="MODEL", help="first train on this simple model's dynamics and renderer (the paper's pre-trained baselines)")
    p.add_argument("--pretrain-cost", metavar="NAME", help="the simple system's task cost, whose -c is the pre-training reward (default: the model's own; e.g. cartpole_paper)")
    p.add_argument("--pretrain-episodes", type=int, help="episodes on the simple system (default: the preset's)")
    p.add_argument("--seed", type=int, help="random seed (default 0)")
    p.add_argument("--episodes", type=int, help="training episodes on --env (default: the preset's)")
    p.add_argument(
        "--preset", choices=("paper", "quick", "smoke", "dmc"), help="the harness's and the baseline's values (default: quick; dmc: CURL's DeepMind Control setting)"
    )
    p.add_argument("--set", metavar="KEY=VALUE", action="append", help="override a baseline hyperparameter or eval_every, eval_tasks, max_steps (repeatable; JSON values)")
    p.add_argument("--device", choices=("cpu", "cuda", "auto"), help="torch device (auto: CUDA if available)")
    p.add_argument("--out", metavar="DIR", help="run directory")
    p.add_argument("--resume", action="store_true", help="continue the run stored in --out (the options given must match it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or per-episode lines (logs, CI)")
    p.set_defaults(func=cmd_baseline)

    p = sub.add_parser("sweep", help="run a grid of runs (variants x seeds) on a process pool or Ray; rerun to continue", description="Run every (task, variant, seed) of the grid into OUT/<variant>/seed-<s>/, sharing one trained perception ensemble. Re-running the same command skips finished runs and resumes stopped ones.")
    p.add_argument("file", nargs="?", metavar="SWEEP.toml", help="sweep file with [sweep] (grid, backend) and [run] (RunConfig values) tables")
    p.add_argument("--model", help="simple model name")
    p.add_argument("--env", help="complex environment name")
    p.add_argument("--cost", metavar="NAME", help="task cost of every LVSPC run, e.g. cartpole_paper (default: the model's own)")
    p.add_argument("--variants", help="comma-separated LVSPC variants and installed baselines, e.g. full,no-gp,curl,planet,curl-pretrained (default: full,no-gp,gp-mean)")
    p.add_argument("--seeds", help="e.g. 0-4 or 0,2,5-7 (default: 0-4)")
    p.add_argument("--preset", choices=("paper", "quick", "smoke"), help="base configuration of every run (default: quick)")
    p.add_argument("--episodes", type=int, help="training episodes per run")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", help="run configuration override for every run (repeatable)")
    p.add_argument("--backend", choices=("local", "ray"), help="local process pool (default) or Ray (pip install 'lvspc-core[ray]')")
    p.add_argument("--workers", type=int, help="runs at once on the local pool (default 1)")
    p.add_argument("--address", help="Ray cluster address passed to ray.init (default: start a local Ray)")
    p.add_argument("--out", metavar="DIR", help="sweep directory")
    p.add_argument("--report", action="store_true", help="write the report when the sweep ends")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("report", help="plots, tables and episode videos of a run or sweep directory", description="Write report.md (success table, plugin versions, config, time per stage), report-success.png (mean and min/max band over seeds per variant), report-returns.png where evaluations recorded returns (against env steps, with any --published returns beside them) and GIFs of recorded episodes.")
    p.add_argument("path", metavar="DIR", help="a run directory (`lvspc run`) or a sweep directory (`lvspc sweep`)")
    p.add_argument("--no-video", action="store_true", help="skip the episode GIFs")
    p.add_argument("--episodes", help="comma-separated episode numbers to render (default: every recorded one)")
    p.add_argument("--fps", type=float, default=10.0, help="frames per second of the GIFs")
    p.add_argument("--published", action="append", default=[], metavar="LABEL@STEPS=MEAN[±SPREAD]", help="a published return to draw beside the measured returns (report-returns.png), e.g. CURL@100000=582±146; repeatable")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser("config", help="print a resolved run configuration, or the reference of every setting", description="Print the configuration that preset → --config → --set resolve to, as TOML that --config reads back (or --json), or with --markdown the settings reference (docs/settings.md).")
    show = p.add_mutually_exclusive_group()
    show.add_argument("--show", action="store_true", help="print the resolved configuration (the default)")
    show.add_argument("--markdown", action="store_true", help="print the reference of every setting (docs/settings.md)")
    p.add_argument("--json", action="store_true", help="JSON instead of TOML")
    p.add_argument("--preset", choices=("paper", "quick", "smoke"), help="base configuration (default: quick)")
    p.add_argument("--config", metavar="FILE", help="TOML file with configuration values")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", help="override, e.g. mppi.noise_std=0.3 (repeatable; JSON values)")
    p.set_defaults(func=cmd_config)

    p = sub.add_parser("cache", help="list or clear the trained-ensemble cache", description="List the perception cache's entries (key, model, env, size, ready or not, created), or remove one entry (by key) or all of them; the cache is $LVSPC_CACHE, else ~/.cache/lvspc.")
    p.add_argument("action", choices=("list", "clear"), help="list the entries, or remove them")
    p.add_argument("key", nargs="?", metavar="KEY", help="with clear: the one entry to remove (default: all)")
    p.add_argument("--cache-dir", metavar="DIR", help="the cache folder (default: $LVSPC_CACHE, else ~/.cache/lvspc)")
    p.set_defaults(func=cmd_cache)

    p = sub.add_parser("select", help="rank the installed simple models for an env by how well each explains it", description="Score every installed simple model that has a renderer and a cost for --env on one log of random actions: σʸ of its ensemble on the env's frames, the one-step likelihood of its identified dynamics, and the share of test starts in regime; print the ranking and write OUT/selection.json and OUT/selection.png (docs/select.md).")
    p.add_argument("--env", required=True, help="complex environment name (`lvspc plugins` lists them)")
    p.add_argument("--models", help="comma-separated simple models to rank (default: every one paired with --env)")
    p.add_argument("--steps", type=int, default=200, help="env steps of random actions in the log (default 200)")
    p.add_argument("--seed", type=int, help="seed of the log's actions and resets (default 0)")
    p.add_argument("--preset", choices=("paper", "quick", "smoke"), help="perception, sysid and filter settings (default: quick)")
    p.add_argument("--config", metavar="FILE", help="TOML file with configuration values")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", help="override, e.g. sysid.uncertainty_threshold=0.1 (repeatable; JSON values)")
    p.add_argument("--checkpoint", metavar="MODEL=PATH", action="append", help="this ensemble checkpoint for MODEL instead of the cache (repeatable)")
    p.add_argument("--device", choices=("cpu", "cuda", "auto"), help="torch device of the ensembles")
    p.add_argument("--out", metavar="DIR", help="where selection.json and selection.png go (default: runs/select_ENV); a folder of other files is refused")
    p.add_argument("--no-progress", action="store_true", help="no progress bars or messages")
    p.set_defaults(func=cmd_select)

    p = sub.add_parser("diagnose", help="study finished run folders (what the learned parts do, why episodes fail, ...)", description="Run the diagnostic NAME on finished run folders; `lvspc diagnose NAME --help` lists its options, `--list` the diagnostics.")
    p.add_argument("--list", action="store_true", help="list the installed diagnostics")
    p.add_argument("name", nargs="?", metavar="NAME", help="the diagnostic (see --list)")
    p.add_argument("arguments", nargs=argparse.REMAINDER, metavar="RUN_DIR [options]", help="the diagnostic's run folders and options")
    p.set_defaults(func=cmd_diagnose)
    for command in sub.choices.values():  # also accepted after the subcommand
        command.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of a failure")
    parser.add_argument("--debug", action="store_true", help="show the traceback of a failure (also: LVSPC_DEBUG=1)")
    return parser


#: Errors that mean "the input is wrong" (a file, an option, the machine), by module: they are printed as one
#: line with exit status 2. Looked up in sys.modules, since a module never imported cannot have raised.
_USER_ERRORS = {
    "lvspc_core.contracts.safe_io": ("ArtifactError",),
    "lvspc_core.config": ("ConfigError",),
    "lvspc_core.devices": ("DeviceError",),
    "lvspc_core.perception.data": ("DatasetError",),
    "lvspc_core.perception.ensemble": ("EnsembleMismatchError",),
    "lvspc_core.perception.training": ("TrainingError",),
    "lvspc_core.harness.runner": ("RunError",),
    "lvspc_core.harness.results": ("RunBusyError",),
    "lvspc_core.harness.sweep": ("SweepError",),
    "lvspc_core.harness.report": ("ReportError",),
    "lvspc_core.contracts.registry": ("LookupFailed",),
}


def _user_error(exc: BaseException) -> str | None:
    """The one line to print for an input error, or None for anything else (a bug: traceback territory)."""
    if isinstance(exc, UsageError):
        return str(exc)
    if isinstance(exc, OSError) and exc.errno == errno.ENOSPC:
        return f"no space left on the device writing {exc.filename or 'a file'}; free some space, or choose another --out or cache_dir"
    if isinstance(exc, OSError) and exc.filename is not None:
        return f"{exc.filename}: {exc.strerror or exc}; check that the path exists and is writable (e.g. another --out or cache_dir)"
    for module, names in _USER_ERRORS.items():
        loaded = sys.modules.get(module)
        if loaded is not None and isinstance(exc, tuple(getattr(loaded, n) for n in names)):
            return str(exc)
    return None


def main(argv: Sequence[str] | None = None) -> int:
    # Before torch (and its OpenMP runtime) is imported: spin-waiting OpenMP threads slow small torch ops
    # 10-20x on a busy machine (docs/perception.md, "Training"); the user's own setting wins.
    os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
    # Before any simulator is imported: MuJoCo renders offscreen only through EGL on a machine without a
    # display (glfw and osmesa fail there, docs/reliability.md); the user's own setting wins.
    os.environ.setdefault("MUJOCO_GL", "egl")
    from lvspc_core.contracts.registry import PluginLoadError

    parser = build_parser()
    args = parser.parse_args(argv)
    debug = args.debug or os.environ.get("LVSPC_DEBUG", "") not in ("", "0")
    try:
        return int(args.func(args))
    except KeyboardInterrupt:  # every stage checkpoints or resumes what it finished, so a rerun continues
        if debug:
            raise
        print(f"lvspc {args.command}: interrupted; rerun the same command to continue", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # `lvspc plugins --json | head`: the reader has gone, so there is no one to tell
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no second error at interpreter exit
        return 141
    except PluginLoadError as exc:  # strict mode: a plugin failed to load
        if debug:
            raise
        print(f"lvspc {args.command}: {exc}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:
        if debug:
            raise
        line = _user_error(exc)
        if line is None:
            print(f"lvspc {args.command}: internal error: {type(exc).__name__}: {exc} (rerun with --debug for the traceback)", file=sys.stderr)
            return EXIT_FAILED
        print(f"lvspc {args.command}: {' '.join(line.split())}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover - `python -m lvspc_core.cli`
    sys.exit(main())
