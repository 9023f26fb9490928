"""``lvspc report RUN_OR_SWEEP_DIR``: pictures and tables a researcher reads instead of JSON.

For a sweep (``sweep.json``) or any folder of run directories, and for a single run, writes next to them:

* ``report-success.png`` — success rate on the test tasks versus training episodes, one panel per task and
  one line per variant: the mean over seeds with a min/max band (the paper's Figure 3);
* ``report-returns.png`` — where evaluations recorded returns (baselines, DeepMind Control tasks): the mean
  test return versus training env steps, as RL papers plot it, with any published returns beside it;
* ``report.md`` — the same numbers as a Markdown table, then plugin versions, the configuration, time spent
  per stage, why episodes failed, and how often each test task failed (a hard task shows there);
* ``videos/…/episode-NNNN.gif`` — for every recorded episode (``record_episodes``), drawn by
  :mod:`lvspc_core.harness.episode_video`: the observation, the ensemble's estimate μʸ ± σʸ over time with
  the MPPI plan for the next steps, and, for observed coordinates that come as x/y pairs (names differing
  only in an ``x`` ↔ ``y`` token, e.g. ``p_x_mass`` / ``p_y_mass``), a world-frame panel with σ ellipses and
  the planned path (the paper's Figure 2 b–c).

Everything is read from the files a run leaves (``summary.json`` or, while a run is still going,
``evaluations.jsonl``), so a report can be made of a sweep that is still running.
"""

from __future__ import annotations

import io
import json
import re
import zlib
from collections import Counter
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from lvspc_core.config import models_label
from lvspc_core.harness.episode_video import render_episode_video
from lvspc_core.harness.results import RunDirectory, atomic_write_bytes, read_json, read_jsonl
from lvspc_core.variants import VARIANT_NAMES

REPORT_FILE = "report.md"
PLOT_FILE = "report-success.png"
RETURNS_PLOT_FILE = "report-returns.png"
VIDEO_DIR = "videos"
#: One colour per variant, the same in every figure (baselines too; a pre-trained one shares its colour, dotted).
VARIANT_COLOURS = {
    "full": "tab:blue",
    "no-gp": "tab:orange",
    "gp-mean": "tab:green",
    "nominal": "tab:gray",
    "curl": "tab:red",
    "planet": "tab:purple",
    "random": "black",
}
#: Colours for variants the table above does not name (a third party's baseline), picked by name so a
#: variant keeps its colour from figure to figure and never takes one of the named variants'.
SPARE_COLOURS = ("tab:brown", "tab:pink", "tab:olive", "tab:cyan")


def variant_colour(variant: str) -> str:
    """The variant's colour in every figure; a pre-trained baseline shares its own (drawn dotted)."""
    name = variant.removesuffix("-pretrained")
    return VARIANT_COLOURS.get(name) or SPARE_COLOURS[zlib.crc32(name.encode()) % len(SPARE_COLOURS)]
#: The success rate whose first episode the table reports (the paper compares methods at ~90 %).
TARGET_SUCCESS = 0.9


class ReportError(RuntimeError):
    """The path holds nothing to report on; the message says what was expected."""


# ----------------------------------------------------------------------------------------------- loading


@dataclass
class RunRecord:
    """What one run directory holds, as plain values."""

    root: Path
    config: dict[str, Any]
    summary: dict[str, Any] | None
    evaluations: list[dict[str, Any]]
    metrics: list[dict[str, Any]]
    timings: list[dict[str, Any]]
    plugins: dict[str, Any]
    panel_model: str | None = None  # set by :func:`find_runs` for a baseline without a model: see ``task``

    @property
    def task(self) -> tuple[str, str]:
        """(model, env); a run that switches between models (``switch_models``) has model "first+second+...".
        A baseline run on an env with no single paired model has model "-", unless the report holds one model
        on its env: then it reports beside that model's runs (a from-scratch baseline beside its pre-trained
        twin, or beside LVSPC)."""
        model = self.panel_model or models_label(str(self.config.get("model") or "-"), self.config.get("switch_models", ()))
        return (model, str(self.config["env"]))

    @property
    def variant(self) -> str:
        return str(self.config["variant"])

    @property
    def baseline(self) -> bool:
        """An RL baseline's run (``lvspc baseline``), not LVSPC's."""
        return "algo" in self.config

    @property
    def seed(self) -> int:
        return int(self.config["seed"])

    @property
    def finished(self) -> bool:
        return self.summary is not None and int(self.summary.get("episodes", 0)) >= int(self.config["episodes"])


def load_run(root: Path) -> RunRecord:
    rd = RunDirectory(root)
    if not rd.exists():
        raise ReportError(f"{root} is not a run directory (no config.json)")
    summary = read_json(rd.summary) if rd.summary.exists() else None
    plugins = read_json(rd.plugins) if rd.plugins.exists() else {}
    return RunRecord(
        root=Path(root),
        config=rd.stored_config(),
        summary=summary,
        evaluations=read_jsonl(rd.evaluations),
        metrics=read_jsonl(rd.metrics),
        timings=read_jsonl(rd.timings),
        plugins=plugins,
    )


def find_runs(path: Path) -> list[RunRecord]:
    """The runs under ``path``: itself, or those listed in its ``sweep.json`` (in grid order) and then every
    other run directory below it (a second sweep on the same ``--out`` rewrites ``sweep.json`` with its own grid)."""
    path = Path(path)
    if RunDirectory(path).exists():
        return [load_run(path)]
    sweep = path / "sweep.json"
    listed = [path / r["dir"] for r in json.loads(sweep.read_text())["runs"]] if sweep.exists() else []
    dirs = listed + sorted({p.parent for p in path.rglob("config.json")} - set(listed))
    runs = [load_run(d) for d in dirs if RunDirectory(d).exists()]
    if not runs:
        raise ReportError(f"{path} holds no run (no config.json in it or below it); point it at a run or sweep directory")
    models_on: dict[str, set[str]] = {}
    for r in runs:
        if r.task[0] != "-":
            models_on.setdefault(r.task[1], set()).add(r.task[0])
    for r in runs:
        if r.task[0] == "-" and len(models_on.get(r.task[1], ())) == 1:
            (r.panel_model,) = models_on[r.task[1]]
    return runs


# ----------------------------------------------------------------------------------------------- curves


@dataclass(frozen=True)
class Curve:
    """Success rate versus training episodes over seeds: mean, min, max and how many seeds at each point."""

    episodes: np.ndarray
    mean: np.ndarray
    low: np.ndarray
    high: np.ndarray
    count: np.ndarray
    seeds: tuple[int, ...]
    baseline: bool = False
    #: training env steps before each evaluation, mean over the seeds at it (return curves only)
    env_steps: np.ndarray | None = None


def _over_seeds(by_episode: Mapping[int, Sequence[float]], seeds: Iterable[int], baseline: bool, env_steps: Mapping[int, Sequence[int]] | None = None) -> Curve:
    episodes = sorted(by_episode)
    values = [np.asarray(by_episode[k], dtype=float) for k in episodes]
    return Curve(
        episodes=np.asarray(episodes, dtype=int),
        mean=np.asarray([v.mean() for v in values]),
        low=np.asarray([v.min() for v in values]),
        high=np.asarray([v.max() for v in values]),
        count=np.asarray([v.size for v in values], dtype=int),
        seeds=tuple(sorted(seeds)),
        baseline=baseline,
        env_steps=None if env_steps is None else np.asarray([np.mean(env_steps[k]) for k in episodes]),
    )


def curve(runs: Sequence[RunRecord]) -> Curve:
    """Aggregate the evaluations of runs of one variant; a point uses every seed that has reached it."""
    by_episode: dict[int, list[float]] = {}
    evaluated = []  # a run stopped before its first evaluation adds no seed to the curve
    for r in runs:
        evaluations = r.summary["evaluations"] if r.summary else r.evaluations
        for e in evaluations:
            by_episode.setdefault(int(e["episode"]), []).append(float(e["success_rate"]))
        if evaluations:
            evaluated.append(r.seed)
    return _over_seeds(by_episode, evaluated, any(r.baseline for r in runs))


def _variant_order(names: Iterable[str]) -> list[str]:
    names = set(names)
    return [v for v in VARIANT_NAMES if v in names] + sorted(names - set(VARIANT_NAMES))


def _table_head(title: str, lead: Sequence[str], variants: Sequence[str], variant_align: str) -> list[str]:
    """A per-(model, env) table's title and header rows: the ``lead`` columns right-aligned, then one column
    per variant aligned by ``variant_align`` (``"---|"`` or ``"---:|"``)."""
    return [title, "| " + " | ".join([*lead, *variants]) + " |", "|" + "---:|" * len(lead) + variant_align * len(variants)]


def aggregate(runs: Sequence[RunRecord]) -> dict[tuple[str, str], dict[str, Curve]]:
    """(model, env) → variant → :class:`Curve`."""
    groups: dict[tuple[str, str], dict[str, list[RunRecord]]] = {}
    for r in runs:
        groups.setdefault(r.task, {}).setdefault(r.variant, []).append(r)
    return {
        task: {v: curve(variants[v]) for v in _variant_order(variants)} for task, variants in sorted(groups.items())
    }


def plot_curves(curves: Mapping[tuple[str, str], Mapping[str, Curve]], path: Path) -> Path:
    """The Figure-3 plot: one panel per task, mean line and min/max band per variant (PNG, atomic); a point
    that not every seed of its variant has reached yet (runs still going) is a hollow marker off the line."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(curves)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.6), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for variant, c in curves[task].items():
            _draw_curve(ax, c.episodes, c, variant)
        ax.set_title(f"{task[0]} / {task[1]}")
        if any(c.baseline for c in curves[task].values()):
            # Baselines take 10-100x the episodes (the paper's Fig. 3b/3d): a log axis, linear below 1 to show 0.
            ax.set_xscale("symlog", linthresh=1.0)
            ax.set_xlim(left=0)
            ax.set_xlabel("training episodes (log scale)")
        else:
            ax.set_xlabel("training episodes")
        ax.set_ylabel("success rate on test tasks")
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return _save_figure(fig, path)


def _draw_curve(ax: Any, x: np.ndarray, c: Curve, variant: str) -> None:
    """One variant's mean line over the points every seed has reached, its min/max band, and hollow unjoined
    markers for points only some seeds have reached yet (runs still going), so the mean's seeds show."""
    colour = variant_colour(variant)
    style = (":" if variant.endswith("-pretrained") else "--") if c.baseline else "-"
    label = f"{variant} ({len(c.seeds)} seed{'s' if len(c.seeds) != 1 else ''})"
    every = c.count == len(c.seeds)
    ax.plot(x[every], c.mean[every], marker="o", ms=3, color=colour, ls=style, label=label)
    if len(c.seeds) > 1:
        ax.fill_between(x[every], c.low[every], c.high[every], color=colour, alpha=0.2, linewidth=0)
    if not every.all():
        ax.plot(x[~every], c.mean[~every], marker="o", ms=4, mfc="none", color=colour, ls="none")


def _save_figure(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
    return path


def curves_table(curves: Mapping[tuple[str, str], Mapping[str, Curve]]) -> str:
    """Markdown: per task, one row per evaluated episode, one column per variant ``mean [min, max]``."""
    out = []
    for task, variants in curves.items():
        names = list(variants)
        episodes = sorted({int(k) for c in variants.values() for k in c.episodes})
        out.append(f"**{task[0]} / {task[1]}** — success rate on the test tasks, mean [min, max] over seeds\n")
        out.append("| episodes | " + " | ".join(names) + " |")
        out.append("|---:|" + "---:|" * len(names))
        for k in episodes:
            cells = []
            for v in names:
                c = variants[v]
                hit = np.flatnonzero(c.episodes == k)
                if hit.size == 0:
                    cells.append("—")
                    continue
                i = int(hit[0])
                partial = f" ({c.count[i]}/{len(c.seeds)})" if c.count[i] < len(c.seeds) else ""
                cells.append(f"{c.mean[i]:.2f} [{c.low[i]:.2f}, {c.high[i]:.2f}]{partial}")
            out.append(f"| {k} | " + " | ".join(cells) + " |")
        out.append(f"| first mean ≥ {TARGET_SUCCESS:.2f} | " + " | ".join(_first_reaching(variants[v]) for v in names) + " |")
        out.append("| best mean | " + " | ".join(_best(variants[v]) for v in names) + " |")
        out.append("")
    return "\n".join(out)


def _first_reaching(c: Curve) -> str:
    hit = np.flatnonzero(c.mean >= TARGET_SUCCESS - 1e-9)
    return f"episode {int(c.episodes[hit[0]])}" if hit.size else "not reached"


def _best(c: Curve) -> str:
    if c.mean.size == 0:
        return "—"
    i = int(np.argmax(c.mean))
    return f"{c.mean[i]:.2f} at episode {int(c.episodes[i])}"


# ----------------------------------------------------------------------------------------------- summary


def _common_config(runs: Sequence[RunRecord]) -> tuple[dict[str, Any], list[str]]:
    """The config values shared by all runs, and the top-level keys that vary between them."""
    first = runs[0].config
    varying = sorted(k for k in first if any(r.config.get(k) != first[k] for r in runs))
    return {k: v for k, v in first.items() if k not in varying}, varying


def _toml_value(value: Any) -> str:
    if value is None:
        return '"none"'  # TOML has no null; shown only, never parsed back
    return json.dumps(value)


def _config_block(config: Mapping[str, Any]) -> str:
    flat = [f"{k} = {_toml_value(v)}" for k, v in config.items() if not isinstance(v, Mapping)]
    sections = [
        f"[{k}]\n" + "\n".join(f"{kk} = {_toml_value(vv)}" for kk, vv in v.items())
        for k, v in config.items()
        if isinstance(v, Mapping)
    ]
    return "```toml\n" + "\n".join(flat) + ("\n\n" + "\n\n".join(sections) if sections else "") + "\n```"


def _stage_table(runs: Sequence[RunRecord]) -> str:
    stages: dict[str, list[float]] = {}
    for r in runs:
        if r.summary:
            for k, v in r.summary.get("timings", {}).items():
                stages.setdefault(k, []).append(float(v))
    if not stages:
        return "No finished run yet: times per stage appear once a run has written its summary.json.\n"
    lines = ["| stage | total (s) | mean per run (s) |", "|---|---:|---:|"]
    for k, values in stages.items():
        lines.append(f"| {k.removesuffix('_s')} | {sum(values):.1f} | {np.mean(values):.1f} |")
    steps = [t["control_step_s"] for r in runs for t in r.timings if "control_step_s" in t]
    if steps:
        lines.append(f"\nMean control step (perception + filter + MPPI): {1000 * float(np.mean(steps)):.1f} ms.")
    return "\n".join(lines) + "\n"


def _reason(text: object) -> str:
    """A failure reason without its step number, so that equal causes count together."""
    return re.sub(r" at step \d+", "", str(text or "unknown"))


def _failure_table(runs: Sequence[RunRecord]) -> str:
    counts: dict[str, int] = {}
    learning: dict[str, int] = {}
    total = 0
    for r in runs:
        for m in r.metrics:
            total += 1
            if not m.get("success"):
                reason = _reason(m.get("failure_reason"))
                counts[reason] = counts.get(reason, 0) + 1
            for key in ("sysid_failure", "gp_failure"):
                if m.get(key):
                    learning[key.removesuffix("_failure")] = learning.get(key.removesuffix("_failure"), 0) + 1
    if not total:
        return "No training episode finished yet.\n"
    lines = [f"{total} training episodes; outcomes other than success:", "", "| reason | episodes |", "|---|---:|"]
    lines += [f"| {k} | {v} |" for k, v in sorted(counts.items(), key=lambda kv: -kv[1])] or ["| (none) | 0 |"]
    if learning:
        lines.append("")
        lines.append("Learning steps skipped after a numerical failure: " + ", ".join(f"{k} {v}" for k, v in learning.items()) + ".")
    return "\n".join(lines) + "\n"


def _rho(values: Sequence[float]) -> str:
    return "(" + ", ".join(f"{float(v):.2f}" for v in values) + ")"


def _learning_table(runs: Sequence[RunRecord]) -> str:
    """Per (model, env): each variant's mean steps per training episode of every env event, then each LVSPC
    run's ρ after its first and its last episode.

    Why: success alone cannot say whether sysid moved ρ or whether the plans changed where they go (e.g. how
    long an episode spends in a region the model gets wrong); both are the learning's own evidence.
    """
    groups: dict[tuple[str, str], list[RunRecord]] = {}
    for r in runs:
        if r.metrics:
            groups.setdefault(r.task, []).append(r)
    if not groups:
        return "No training episode finished yet.\n"
    out = []
    for (model, env), members in sorted(groups.items()):
        by_variant: dict[str, list[RunRecord]] = {}
        for r in members:
            by_variant.setdefault(r.variant, []).append(r)
        names = sorted({e for r in members for m in r.metrics for e in m.get("events", {})})
        out.append(f"**{model} / {env}** — steps per training episode in which each env event held, mean over every episode of every seed\n")
        out.append("| variant | episodes | " + " | ".join(names) + " |")
        out.append("|---|---:|" + "---:|" * len(names))
        order = _variant_order(by_variant)
        for variant in order:
            rows = [m for r in by_variant[variant] for m in r.metrics]
            cells = [f"{np.mean([float(m.get('events', {}).get(e, 0)) for m in rows]):.1f}" for e in names]
            out.append(f"| {variant} | {len(rows)} | " + " | ".join(cells) + " |")
        fitted = sorted((r for r in members if any("rho" in m for m in r.metrics)), key=lambda r: (order.index(r.variant), r.seed))
        if fitted:
            out += ["", "| run | ρ after episode 1 | ρ after the last episode | episodes |", "|---|---|---|---:|"]
            for r in fitted:
                with_rho = [m for m in r.metrics if "rho" in m]
                out.append(f"| {r.variant} seed {r.seed} | {_rho(with_rho[0]['rho'])} | {_rho(with_rho[-1]['rho'])} | {with_rho[-1]['episode']} |")
        out.append("")
    return "\n".join(out)


def _test_task_table(runs: Sequence[RunRecord]) -> str:
    """Per (model, env), failed test episodes per test task and variant, over every evaluation of every seed.

    Why: a success rate hides whether failures are spread out or come from one hard task; a task that fails
    in every variant points at the controller or the task, one that fails in a single variant at its learning.
    """
    groups: dict[tuple[str, str], dict[str, dict[int, list[str | None]]]] = {}
    for r in runs:
        per_task = groups.setdefault(r.task, {}).setdefault(r.variant, {})
        for e in r.evaluations:
            for t in e.get("tasks", []):
                per_task.setdefault(int(t["task"]), []).append(None if t["success"] else _reason(t.get("failure_reason")))
    groups = {task: variants for task, variants in groups.items() if any(variants.values())}
    if not groups:
        return "No evaluation recorded its test tasks yet.\n"
    out = []
    for (model, env), variants in sorted(groups.items()):
        names = _variant_order(variants)
        what = "failed / evaluated test episodes per test task, every evaluation of every seed"
        out += _table_head(f"**{model} / {env}** — {what}\n", ["test task"], names, "---|")
        for index in sorted({i for v in variants.values() for i in v}):
            cells = []
            for name in names:
                outcomes = variants[name].get(index, [])
                failed = Counter(o for o in outcomes if o is not None)
                reasons = ", ".join(f"{k} {n}" for k, n in sorted(failed.items(), key=lambda kv: (-kv[1], kv[0])))
                cells.append((f"{failed.total()} / {len(outcomes)}" + (f" ({reasons})" if reasons else "")) if outcomes else "—")
            out.append(f"| {index} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


#: (model, env) → variant → evaluation episode → one (seed, training env steps, mean test return) per seed.
Returns = dict[tuple[str, str], dict[str, dict[int, list[tuple[int, int, float]]]]]


def _returns(runs: Sequence[RunRecord]) -> Returns:
    """Every evaluation that recorded a return (a baseline's or an env scored by its return), by task and variant."""
    groups: Returns = {}
    for r in runs:
        for e in r.evaluations:
            if "mean_return" in e:
                per_variant = groups.setdefault(r.task, {}).setdefault(r.variant, {})
                per_variant.setdefault(int(e["episode"]), []).append((r.seed, int(e["env_steps"]), float(e["mean_return"])))
    return {task: {v: variants[v] for v in _variant_order(variants)} for task, variants in sorted(groups.items())}


def returns_table(runs: Sequence[RunRecord]) -> str | None:
    """Per (model, env), each variant's mean test-episode return at each evaluation, as mean ± std over the seeds
    that reached it, with the training env steps before it; None when no evaluation recorded a return.

    Why: an env without a goal (a DeepMind Control task) is scored by its return alone, and RL papers report
    their baselines' returns against env steps, so this is the number to hold against theirs.
    """
    groups = _returns(runs)
    if not groups:
        return None
    out = []
    for (model, env), variants in groups.items():
        what = "mean return over the test tasks: mean ± std over seeds (seeds)"
        out += _table_head(f"**{model} / {env}** — {what}\n", ["episode", "env steps"], list(variants), "---:|")
        for episode in sorted({k for v in variants.values() for k in v}):
            steps = {s for v in variants.values() for _, s, _ in v.get(episode, [])}
            span = f"{min(steps)}" if len(steps) == 1 else f"{min(steps)}–{max(steps)}"
            cells = []
            for points in variants.values():
                values = [ret for _, _, ret in points.get(episode, [])]
                cells.append(f"{np.mean(values):.1f} ± {np.std(values):.1f} ({len(values)})" if values else "—")
            out.append(f"| {episode} | {span} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def return_curves(runs: Sequence[RunRecord]) -> dict[tuple[str, str], dict[str, Curve]]:
    """(model, env) → variant → the mean test return per evaluation over seeds, with its env steps."""
    baseline = {(r.task, r.variant): r.baseline for r in runs}
    curves: dict[tuple[str, str], dict[str, Curve]] = {}
    for task, variants in _returns(runs).items():
        for variant, points in variants.items():
            seeds = {seed for p in points.values() for seed, _, _ in p}
            by_episode = {k: [ret for _, _, ret in p] for k, p in points.items()}
            steps = {k: [s for _, s, _ in p] for k, p in points.items()}
            curves.setdefault(task, {})[variant] = _over_seeds(by_episode, seeds, baseline[(task, variant)], steps)
    return curves


@dataclass(frozen=True)
class PublishedReturn:
    """A return a paper reports for a method at a number of env steps (its mean, and the ± it gives), drawn
    beside the measured curves so a reader sees where a reimplementation lands against the original."""

    label: str
    env_steps: int
    mean: float
    spread: float | None = None

    FORMAT = "LABEL@ENV_STEPS=MEAN or LABEL@ENV_STEPS=MEAN±SPREAD (+- for ±), e.g. CURL@100000=582±146"
    _PATTERN = re.compile(r"(?P<label>[^@=]*[^@=\s])\s*@\s*(?P<steps>\d[\d_]*)\s*=\s*(?P<mean>-?\d+(?:\.\d*)?)\s*(?:(?:±|\+-)\s*(?P<spread>\d+(?:\.\d*)?))?")

    @classmethod
    def parse(cls, text: str) -> PublishedReturn:
        match = cls._PATTERN.fullmatch(text.strip())
        if match is None:
            raise ReportError(f"published return {text!r} is not {cls.FORMAT}")
        spread = match["spread"]
        return cls(match["label"].strip(), int(match["steps"]), float(match["mean"]), None if spread is None else float(spread))


def plot_returns(curves: Mapping[tuple[str, str], Mapping[str, Curve]], path: Path, published: Sequence[PublishedReturn] = ()) -> Path:
    """Mean test return against training env steps, one panel per task, as RL papers plot it: mean line and
    min/max band per variant (hollow markers: points not every seed has reached), and ``published`` returns as
    black markers with their ± bars in every panel (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    tasks = list(curves)
    fig, axes = plt.subplots(1, len(tasks), figsize=(5.2 * len(tasks), 3.6), squeeze=False)
    markers = {label: m for label, m in zip(dict.fromkeys(p.label for p in published), "sD^vP*X")}
    for ax, task in zip(axes[0], tasks):
        for variant, c in curves[task].items():
            assert c.env_steps is not None
            _draw_curve(ax, c.env_steps, c, variant)
        for label, marker in markers.items():
            points = [p for p in published if p.label == label]
            ax.errorbar([p.env_steps for p in points], [p.mean for p in points], yerr=[p.spread or 0.0 for p in points],
                        color="black", marker=marker, ms=6, mfc="none", ls="none", capsize=3, label=f"{label} (published)")  # fmt: skip
        ax.set_title(f"{task[0]} / {task[1]}")
        ax.set_xlabel("training env steps")
        ax.set_ylabel("mean return on test tasks")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    return _save_figure(fig, path)


def _versions(runs: Sequence[RunRecord]) -> str:
    seen: dict[str, set[str]] = {}
    providers: dict[str, str] = {}
    for r in runs:
        for dist, version in r.plugins.get("versions", {}).items():
            seen.setdefault(dist, set()).add(str(version))
        for kind, provider in r.plugins.get("providers", {}).items():
            providers.setdefault(kind, str(provider))
    if not seen:
        return "No plugins.json found.\n"
    lines = ["| distribution | version |", "|---|---|"]
    lines += [f"| {d} | {', '.join(sorted(v))}{' (differs between runs!)' if len(v) > 1 else ''} |" for d, v in sorted(seen.items())]
    if providers:
        lines += ["", "Components: " + ", ".join(f"{k}: {v}" for k, v in sorted(providers.items())) + "."]
    return "\n".join(lines) + "\n"


def _runs_table(runs: Sequence[RunRecord], root: Path) -> str:
    lines = ["| run | episodes | final success | training success | status |", "|---|---:|---:|---:|---|"]
    for r in sorted(runs, key=lambda r: (r.task, _variant_order([r.variant]), r.seed)):
        done = len(r.metrics)
        evaluations = r.summary["evaluations"] if r.summary else r.evaluations
        final = f"{evaluations[-1]['success_rate']:.2f}" if evaluations else "—"
        train = f"{np.mean([m['success'] for m in r.metrics]):.2f}" if r.metrics else "—"
        status = "finished" if r.finished else "running or stopped (resume it)"
        rel = r.root.relative_to(root).as_posix() if r.root != root else "."
        lines.append(f"| `{rel}` | {done}/{r.config['episodes']} | {final} | {train} | {status} |")
    return "\n".join(lines) + "\n"


def episode_files(run: RunRecord) -> list[Path]:
    folder = RunDirectory(run.root).episodes
    return sorted(folder.glob("episode-*.npz")) if folder.exists() else []


# ----------------------------------------------------------------------------------------------- report


@dataclass
class ReportFiles:
    """What :func:`report` wrote."""

    markdown: Path
    plot: Path
    videos: list[Path] = field(default_factory=list)
    returns_plot: Path | None = None  # when an evaluation recorded a return


def report(
    path: str | Path,
    video: bool = True,
    episodes: Sequence[int] | None = None,
    fps: float = 10.0,
    stride: int = 1,
    published: Sequence[PublishedReturn] = (),
) -> ReportFiles:
    """Write ``report.md``, ``report-success.png``, ``report-returns.png`` (when evaluations recorded returns;
    with the ``published`` returns beside them) and (``video``) GIFs of recorded episodes under ``path``.

    ``episodes`` limits the videos to those episode numbers (default: every recorded one).
    """
    root = Path(path)
    runs = find_runs(root)
    curves = aggregate(runs)
    plot = plot_curves(curves, root / PLOT_FILE)
    returned = return_curves(runs)
    returns_plot = plot_returns(returned, root / RETURNS_PLOT_FILE, published) if returned else None
    videos: list[Path] = []
    if video:
        for r in runs:
            for npz in episode_files(r):
                number = int(npz.stem.split("-")[-1])
                if episodes is not None and number not in episodes:
                    continue
                rel = r.root.relative_to(root) if r.root != root else Path()
                videos.append(render_episode_video(npz, root / VIDEO_DIR / rel / f"{npz.stem}.gif", fps=fps, stride=stride))
    common, varying = _common_config(runs)
    returns = returns_table(runs)
    single = len(runs) == 1
    title = f"Run {runs[0].task[0]}/{runs[0].task[1]} {runs[0].variant} seed {runs[0].seed}" if single else f"Sweep of {len(runs)} runs"
    parts = [
        f"# {title}\n",
        f"![success rate versus episodes]({PLOT_FILE})\n",
        curves_table(curves),
        *(["## Returns\n", f"![mean test return versus training env steps]({RETURNS_PLOT_FILE})\n", returns] if returns else []),
        "## Runs\n",
        _runs_table(runs, root),
        "## Why episodes failed\n",
        _failure_table(runs),
        "## Test tasks\n",
        _test_task_table(runs),
        "## What the learning did\n",
        _learning_table(runs),
        "## Time per stage\n",
        _stage_table(runs),
        "## Plugin versions\n",
        _versions(runs),
        "## Configuration\n",
        (f"Varies between runs: {', '.join(varying)}. Shared:\n\n" if varying else "") + _config_block(common) + "\n",
    ]
    if videos:
        parts += ["## Episode videos\n"] + [f"- [{v.relative_to(root).as_posix()}]({v.relative_to(root).as_posix()})" for v in videos] + [""]
    markdown = root / REPORT_FILE
    atomic_write_bytes(markdown, "\n".join(parts).encode())
    return ReportFiles(markdown, plot, videos, returns_plot)
