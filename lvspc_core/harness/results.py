"""The run directory: what a run leaves on disk, written so that a kill never corrupts it.

Layout of ``OUT/``::

    config.json        the resolved RunConfig (feed it back with --config after converting, or read it)
    plugins.json       which distribution and version provided each component
    metrics.jsonl      one JSON line per training episode (success, steps, cost, events, failure reason, ρ, …)
    evaluations.jsonl  one JSON line per evaluation on the env's fixed test tasks
    timings.jsonl      one JSON line per training episode: wall-clock seconds per stage (never deterministic)
    summary.json       evaluations [{"episode", "env_steps", "success_rate", "mean_return"}, ...], timings, final ρ
    state.safetensors  the learned state after the last completed episode (ρ, GP, data D, RNG states), through
                       lvspc_core.contracts.safe_io: a non-executable format (an old pickle-based state.pt is refused)
    success.png        success rate on the test tasks versus training episodes
    episodes/          episode-NNNN.npz: recorded frames of the episodes in ``record_episodes`` (for videos)
    .lvspc             written first: marks the folder as a run lvspc made (any other non-empty --out is refused)
    tb/                TensorBoard event files of the same records, when tensorboard is installed (live_view.py)
    .lock              held (flock) by the process running the run, so two never write it at once
    run.log            progress lines of a run executed by ``lvspc sweep`` (appended on every resume)

Every file is replaced atomically (write to a temporary file in the same folder, fsync, rename; never through
a link, lvspc_core/contracts/safe_io.py). The state is written after the JSON-lines files it covers and is the one record
of how far a run got: a resume rewrites the JSON-lines files from it, so each episode appears exactly once.
With the same seed on the same machine (CPU), ``metrics.jsonl`` and ``evaluations.jsonl`` are identical
byte for byte: every wall-clock figure lives in ``timings.jsonl`` and ``summary.json`` instead.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Collection, Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from lvspc_core.contracts.safe_io import ArtifactError, LockHeld, atomic_write_bytes, exclusive_lock, load_tree, own_folder, save_tree
from lvspc_core.contracts.specs import parse_env_id

if TYPE_CHECKING:  # pragma: no cover - typing only
    from lvspc_core.config import RunConfig
    from lvspc_core.contracts.registry import Registry


class RunError(RuntimeError):
    """A run cannot start or continue; the message says why and what to do."""


class RunBusyError(RuntimeError):
    """Another live process holds this run directory's lock (e.g. a worker orphaned by a killed sweep)."""


def atomic_write_json(path: Path, value: Any) -> None:
    atomic_write_bytes(path, (json.dumps(value, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def read_json(path: Path) -> Any:
    """A JSON file lvspc wrote; one that does not parse is an :class:`~lvspc_core.contracts.safe_io.ArtifactError` naming it."""
    try:
        return json.loads(Path(path).read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ArtifactError(f"{path} is not valid JSON ({exc}); it was damaged: rerun what wrote it") from None


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    """The rows of a JSON-lines file lvspc wrote. Every such file is replaced atomically, so a line that does
    not parse is damage, never a kill: an :class:`~lvspc_core.contracts.safe_io.ArtifactError` naming file and line."""
    if not path.exists():
        return []
    rows = []
    remedy = "it was damaged: `lvspc run --resume` on its run rewrites it from the run's state"
    try:
        lines = path.read_text().splitlines()
    except UnicodeDecodeError as exc:
        raise ArtifactError(f"{path} is not UTF-8 text ({exc.reason}); {remedy}") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except (json.JSONDecodeError, RecursionError) as exc:
            raise ArtifactError(f"{path}, line {number}: not valid JSON ({getattr(exc, 'msg', exc)}); {remedy}") from None
        if not isinstance(row, dict):
            raise ArtifactError(f"{path}, line {number}: not a JSON object; {remedy}")
        rows.append(row)
    return rows


class RunDirectory:
    """Reads and writes one run's files."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    config = property(lambda self: self.root / "config.json")
    plugins = property(lambda self: self.root / "plugins.json")
    metrics = property(lambda self: self.root / "metrics.jsonl")
    evaluations = property(lambda self: self.root / "evaluations.jsonl")
    summary = property(lambda self: self.root / "summary.json")
    state = property(lambda self: self.root / "state.safetensors")
    legacy_state = property(lambda self: self.root / "state.pt")
    plot = property(lambda self: self.root / "success.png")
    timings = property(lambda self: self.root / "timings.jsonl")
    episodes = property(lambda self: self.root / "episodes")
    lock_file = property(lambda self: self.root / ".lock")

    def exists(self) -> bool:
        return self.config.exists()

    def claim(self) -> None:
        """Make ``root`` a run folder, or refuse (:class:`~lvspc_core.contracts.safe_io.ForeignFolderError`) an existing
        folder of someone else's files; a run of an older lvspc (no marker) is recognised by its state file."""
        own_folder(self.root, "run", made_before_marker=(self.state.name, self.legacy_state.name))

    def recorded_env(self) -> str | None:
        """The versioned env id the run was made on (plugins.json), or None where it was not recorded."""
        return self._recorded("env")

    def recorded_cost(self) -> str | None:
        """The versioned cost id the run planned with (plugins.json), or None where it was not recorded."""
        return self._recorded("cost")

    def _recorded(self, key: str) -> str | None:
        try:
            found = json.loads(self.plugins.read_text()).get(key)
        except (OSError, ValueError, AttributeError):
            return None
        return found if isinstance(found, str) else None

    def remove_temporaries(self) -> list[Path]:
        """Delete the half-written temporary files a kill can leave (the real files are never partial)."""
        stale = [p for p in self.root.glob(".*.tmp") if p.is_file()] if self.root.exists() else []
        for p in stale:
            p.unlink(missing_ok=True)
        return stale

    def episode_file(self, episode: int) -> Path:
        return self.episodes / f"episode-{episode:04d}.npz"

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold an exclusive lock on the run for the block; :class:`RunBusyError` if a live process has it.

        The kernel drops the lock when its holder dies, so a SIGKILL never leaves a stale lock behind; a link
        as ``.lock`` is refused (:func:`~lvspc_core.contracts.safe_io.exclusive_lock`). The folder is claimed first.
        """
        self.claim()
        with contextlib.ExitStack() as held:
            try:
                held.enter_context(exclusive_lock(self.lock_file, wait=False))
            except LockHeld as busy:
                raise RunBusyError(f"{self.root} is being run by {busy.holder or 'another process'}; wait for it or stop it first") from None
            yield

    @contextlib.contextmanager
    def held_for_run(self, resume: bool, how_to_start: str) -> Iterator[RunDirectory]:
        """The directory locked (:meth:`lock`) for one run or resumed run, its temporaries removed; a resume of a
        folder that holds no run is refused, naming ``how_to_start`` one instead."""
        if resume and not self.exists():
            raise RunError(f"--resume: {self.root} holds no run (no config.json); {how_to_start}")
        with self.lock():
            self.remove_temporaries()
            yield self

    def save_episode(self, episode: int, frames: list[Mapping[str, Any]], meta: Mapping[str, Any]) -> Path:
        """Recorded frames of one episode as ``episodes/episode-NNNN.npz`` (stacked per key; missing plans NaN).

        Each frame key is stacked over time, e.g. ``image [T, C, H, W]``, ``mu_y``/``sigma_y [T, m]``,
        ``belief [T, n]``, ``plan [T, H+1, n]`` (the MPPI mean rollout from the current belief); a frame whose
        value is missing or empty is NaN there. ``meta`` is a JSON string (names, task, outcome, …).
        """
        import io

        arrays: dict[str, np.ndarray] = {}
        keys = sorted({k for f in frames for k in f})
        for key in keys:
            values = [None if f.get(key) is None else np.asarray(f[key]) for f in frames]
            shape = next((v.shape for v in values if v is not None and v.size > 0), None)
            if shape is None:
                continue
            if all(v is not None and v.shape == shape for v in values):
                arrays[key] = np.stack(values)  # type: ignore[arg-type]
            else:
                arrays[key] = np.stack(
                    [v.astype(np.float64) if v is not None and v.shape == shape else np.full(shape, np.nan) for v in values]
                )
        arrays["meta"] = np.array(json.dumps(dict(meta), sort_keys=True, default=_jsonable))
        buffer = io.BytesIO()
        np.savez_compressed(buffer, **arrays)
        path = self.episode_file(episode)
        atomic_write_bytes(path, buffer.getvalue())
        return path

    def write_lines(self, path: Path, rows: Iterable[Mapping[str, Any]]) -> bool:
        """Replace ``path`` with ``rows``, one JSON line each; False (and nothing written) when it holds them."""
        data = "".join(json.dumps(r, sort_keys=True, default=_jsonable) + "\n" for r in rows).encode()
        if path.exists() and path.read_bytes() == data:
            return False
        atomic_write_bytes(path, data)
        return True

    def save_state(self, state: Mapping[str, Any]) -> None:
        save_tree(self.state, dict(state))

    def completed_episodes(self) -> int:
        """How many training episodes the saved state covers (0 before the first): the one answer to "how far
        is this run", since the state is written after the records it covers (lvspc_core/harness/recorder.py)."""
        if not self.state.exists():
            return 0
        state = load_tree(self.state, self.rerun_hint)
        if not isinstance(state, dict) or type(state.get("episode")) is not int:
            raise ArtifactError(f"{self.state} is not an lvspc run state; {self.rerun_hint}")
        return state["episode"]

    def stored_config(self) -> dict[str, Any]:
        """``config.json`` as stored (an :class:`~lvspc_core.contracts.safe_io.ArtifactError` if it is not JSON)."""
        stored = read_json(self.config)
        if not isinstance(stored, dict):
            raise ArtifactError(f"{self.config} does not hold a configuration; {self.rerun_hint}")
        return stored

    def load_config(self) -> RunConfig:
        """The run's resolved configuration, as the runner stored it in ``config.json``."""
        from pydantic import ValidationError

        from lvspc_core.config import RunConfig

        try:
            return RunConfig.model_validate(self.stored_config())
        except ValidationError as exc:
            raise ArtifactError(f"{self.config} is not a valid run configuration ({exc.errors()[0]['msg']}); {self.rerun_hint}") from None

    @property
    def rerun_hint(self) -> str:
        """The remedy for a run directory whose files cannot be trusted."""
        return f"this run cannot be continued: start it again with another --out (or delete {self.root})"

    def env_id(self, env: str, registry: Registry, resume: bool) -> str:
        """The env a run steps: ``env`` as given (a bare name: the latest version), and on resume the versioned id
        it was made on, so that installing a newer env version never changes a run's task halfway."""
        recorded = self.recorded_env() if resume else None
        if recorded is None:
            return env
        if recorded not in registry.names("env"):
            name = parse_env_id(recorded)[0]
            installed = ", ".join(k for k in registry.names("env") if parse_env_id(k)[0] == name)
            raise RunError(
                f"--resume {self.root}: the run was made on env {recorded}, which no installed plugin provides "
                f"(installed: {installed or 'none'}); install the plugin release that has it, or start a new run"
            )
        return recorded

    def load_state(self, keys: Collection[str]) -> dict[str, Any] | None:
        """The last checkpoint (a dict holding at least ``keys``), or None before the first episode ended. Never
        unpickles anything: a ``state.pt`` of an older lvspc is refused with an
        :class:`~lvspc_core.contracts.safe_io.ArtifactError`."""
        if not self.state.exists():
            if self.legacy_state.exists():
                raise ArtifactError(
                    f"{self.legacy_state} is in the old pickle-based format, which lvspc no longer loads because "
                    f"loading it could run code; {self.rerun_hint}"
                )
            return None
        state = load_tree(self.state, self.rerun_hint)
        if not isinstance(state, dict) or not set(keys) <= set(state):
            raise ArtifactError(f"{self.state} is not an lvspc run state; {self.rerun_hint}")
        return state


def plot_success(evaluations: list[Mapping[str, Any]], path: Path, title: str) -> None:
    """Success rate on the test tasks versus the number of training episodes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    episodes = [e["episode"] for e in evaluations]
    rates = [e["success_rate"] for e in evaluations]
    ax.plot(episodes, rates, marker="o")
    ax.set_xlabel("training episodes")
    ax.set_ylabel("success rate (test tasks)")
    ax.set_ylim(-0.02, 1.02)
    ax.set_title(title)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    import io

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=120)
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())
