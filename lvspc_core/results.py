"""The run directory: what a run leaves on disk, written so that a kill never corrupts it.

Layout of ``OUT/``::

    config.json        the resolved RunConfig (feed it back with --config after converting, or read it)
    plugins.json       which distribution and version provided each component
    metrics.jsonl      one JSON line per training episode (success, steps, cost, events, time, ρ, …)
    evaluations.jsonl  one JSON line per evaluation on the env's fixed test tasks
    summary.json       evaluations [{"episode": k, "success_rate": r}, ...], timings, final ρ
    state.pt           the learned state after the last completed episode (ρ, GP, data D, RNG states)
    success.png        success rate on the test tasks versus training episodes

Every file is replaced atomically (write to a temporary file in the same folder, fsync, rename), and the
JSON-lines files are rewritten from the in-memory record on resume so each episode appears exactly once.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import torch


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_json(path: Path, value: Any) -> None:
    atomic_write_bytes(path, (json.dumps(value, indent=2, sort_keys=True, default=_jsonable) + "\n").encode())


def _jsonable(value: Any) -> Any:
    if hasattr(value, "tolist"):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


def read_jsonl(path: Path) -> list[dict[str, Any]]:
    if not path.exists():
        return []
    rows = []
    for line in path.read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            break  # a line cut by a kill: everything after it is untrusted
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
    state = property(lambda self: self.root / "state.pt")
    plot = property(lambda self: self.root / "success.png")

    def exists(self) -> bool:
        return self.config.exists()

    def write_lines(self, path: Path, rows: Iterable[Mapping[str, Any]]) -> None:
        text = "".join(json.dumps(r, sort_keys=True, default=_jsonable) + "\n" for r in rows)
        atomic_write_bytes(path, text.encode())

    def save_state(self, state: Mapping[str, Any]) -> None:
        import io

        buffer = io.BytesIO()
        torch.save(dict(state), buffer)
        atomic_write_bytes(self.state, buffer.getvalue())

    def load_state(self) -> dict[str, Any] | None:
        if not self.state.exists():
            return None
        return torch.load(self.state, map_location="cpu", weights_only=False)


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
