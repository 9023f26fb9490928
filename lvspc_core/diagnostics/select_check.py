"""Does ``lvspc select``'s first choice have the best LVSPC success? Its ranking against finished runs.

``lvspc select`` ranks simple models without running the task. This checks the ranking against what running
it gives: for each model, the success of finished LVSPC runs on the same env (a sweep folder per model, one run
per seed), and the gate of the validation protocol (docs/results/select.md):

* a model's success is the mean over its seeds of the run's mean success rate over the evaluations at
  ``--episodes`` (default 0, 5, 10, 15, 20), with the standard error over seeds;
* the gate passes when the top-ranked model's success is the highest, where two successes closer than the
  larger of their standard errors count as equal.

    lvspc diagnose select_check OUT/selection.json SWEEP_DIR [SWEEP_DIR ...] [--episodes 0,5,10,15,20]

Each run's model and env come from its own files, so a sweep folder of another env, or two folders of one
model, are refused rather than mixed.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from lvspc_core.diagnostics._load import RunLoadError
from lvspc_core.harness.results import atomic_write_json

DESCRIPTION = "check lvspc select's ranking against finished LVSPC runs of each model (the validation gate)"
DEFAULT_EPISODES = (0, 5, 10, 15, 20)


@dataclass(frozen=True)
class ModelSuccess:
    """One model's measured LVSPC success on the env, beside its place in the ranking."""

    model: str
    rank: int
    seeds: tuple[int, ...]
    per_seed: tuple[float, ...]
    mean: float
    standard_error: float  # 0 with one seed: nothing to estimate it from


@dataclass(frozen=True)
class SelectCheck:
    env: str
    episodes: tuple[int, ...]
    models: tuple[ModelSuccess, ...]  # in the ranking's order
    passed: bool

    @property
    def best(self) -> ModelSuccess:
        return max(self.models, key=lambda m: m.mean)


def run_success(run_dir: Path, episodes: Sequence[int]) -> tuple[str, str, int, float]:
    """(model, versioned env, seed, mean success over ``episodes``) of one finished run folder."""
    try:
        config = json.loads((run_dir / "config.json").read_text())
        env = json.loads((run_dir / "plugins.json").read_text())["env"]
        lines = (run_dir / "evaluations.jsonl").read_text().splitlines()
        rates = {int(r["episode"]): float(r["success_rate"]) for r in map(json.loads, filter(str.strip, lines))}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RunLoadError(f"{run_dir}: not a readable run folder ({exc}); pass the folders `lvspc sweep` wrote") from exc
    missing = [e for e in episodes if e not in rates]
    if missing:
        raise RunLoadError(
            f"{run_dir}: no evaluation at episode(s) {', '.join(map(str, missing))} (it has {sorted(rates)}); "
            "finish the run (`lvspc sweep ... ` again resumes it) or pass --episodes it has"
        )
    return str(config["model"]), str(env), int(config["seed"]), statistics.fmean(rates[e] for e in episodes)


def check(selection: Mapping[str, Any], run_dirs: Sequence[Path], episodes: Sequence[int] = DEFAULT_EPISODES) -> SelectCheck:
    """The ranking in ``selection`` (``selection.json``) held against the runs in ``run_dirs``."""
    ranked = [str(row["model"]) for row in selection["ranking"]]
    env = str(selection["env"])
    found: dict[str, dict[int, float]] = {}
    for run_dir in run_dirs:
        model, run_env, seed, success = run_success(run_dir, episodes)
        if run_env != env:
            raise RunLoadError(f"{run_dir}: a run on {run_env}, but the selection ranks models for {env}; pass runs of {env}")
        if model not in ranked:
            raise RunLoadError(f"{run_dir}: model {model!r} is not in the selection ({', '.join(ranked)})")
        if seed in found.setdefault(model, {}):
            raise RunLoadError(f"{run_dir}: a second run of {model} with seed {seed}; pass each run once")
        found[model][seed] = success
    unmeasured = [m for m in ranked if m not in found]
    if unmeasured:
        raise RunLoadError(f"no runs of {', '.join(unmeasured)}: pass a sweep folder of each ranked model")
    models = tuple(_success(model, rank, found[model]) for rank, model in enumerate(ranked, start=1))
    best = max(models, key=lambda m: m.mean)
    top = models[0]
    passed = best.mean - top.mean < max(top.standard_error, best.standard_error) or top is best
    return SelectCheck(env=env, episodes=tuple(episodes), models=models, passed=passed)


def _success(model: str, rank: int, by_seed: Mapping[int, float]) -> ModelSuccess:
    seeds = tuple(sorted(by_seed))
    values = tuple(by_seed[s] for s in seeds)
    error = statistics.stdev(values) / math.sqrt(len(values)) if len(values) > 1 else 0.0
    return ModelSuccess(model, rank, seeds, values, statistics.fmean(values), error)


def table(result: SelectCheck) -> str:
    episodes = ", ".join(map(str, result.episodes))
    lines = [
        f"{result.env}: LVSPC success (mean over evaluations at episodes {episodes}; mean ± s.e. over seeds)",
        "rank  model                 seeds  success        per seed",
    ]
    for m in result.models:
        per_seed = " ".join(f"{v:.2f}" for v in m.per_seed)
        lines.append(f"{m.rank:>4}  {m.model:<20}  {len(m.seeds):>5}  {m.mean:.3f} ± {m.standard_error:.3f}  {per_seed}")
    verdict = "PASS" if result.passed else "FAIL"
    lines.append(
        f"gate {verdict}: ranked first {result.models[0].model}, highest success {result.best.model}"
        + ("" if result.models[0] is result.best else " (equal within the larger standard error)" if result.passed else "")
    )
    return "\n".join(lines)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("selection", type=Path, help="the selection.json `lvspc select` wrote")
    parser.add_argument("sweeps", type=Path, nargs="+", help="sweep folders (or run folders) of each ranked model's runs")
    parser.add_argument("--episodes", default=",".join(map(str, DEFAULT_EPISODES)), help="evaluations to average (comma-separated)")
    parser.add_argument("--json", type=Path, help="also write the result here")


def run(args: argparse.Namespace) -> int:
    try:
        episodes = tuple(int(e) for e in args.episodes.split(","))
    except ValueError:
        raise RunLoadError(f"--episodes {args.episodes!r}: give comma-separated episode numbers, e.g. 0,5,10,15,20") from None
    try:
        selection = json.loads(args.selection.read_text())
    except (OSError, ValueError) as exc:
        raise RunLoadError(f"{args.selection}: not a readable selection.json ({exc}); pass the file `lvspc select` wrote") from exc
    run_dirs = [p for sweep in args.sweeps for p in _run_folders(sweep)]
    result = check(selection, run_dirs, episodes)
    print(table(result))
    if args.json:
        atomic_write_json(args.json, asdict(result) | {"best": result.best.model})
    return 0 if result.passed else 1


def _run_folders(path: Path) -> list[Path]:
    """``path`` itself when it is a run folder, else every run folder below it (a sweep's variant/seed-k)."""
    if (path / "config.json").is_file():
        return [path]
    found = sorted(p.parent for p in path.glob("**/config.json"))
    if not found:
        raise RunLoadError(f"{path}: holds no run folder (no config.json below it); pass a folder `lvspc sweep` wrote")
    return found
