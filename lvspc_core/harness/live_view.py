"""A live view of a running run: its records as TensorBoard scalars in ``OUT/tb/`` (``tensorboard --logdir runs``).

``metrics.jsonl`` and ``evaluations.jsonl`` stay the run's record (``lvspc report`` reads only them); the event
files are a view of the same rows, written once an episode is committed (records, then state, then the view:
:func:`lvspc_core.harness.recorder.commit_episode`), so a kill can lose a view but never a record. Every numeric leaf of a row becomes a scalar at step = its episode: ``train/success``, ``train/rho/0``,
``train/sysid/nll_after``, ``train/gp/loss_final``, ``eval/success_rate``, ... (booleans as 0/1; strings and
per-task lists are left out).

Optional: without the ``tensorboard`` package (``pip install 'lvspc-core[tensorboard]'``), or with the run's
``tensorboard = false``, nothing is written. A process that continues a run starts a new event file whose
first event purges the earlier ones (TensorBoard's ``purge_step``) and writes every row again, so a resumed run
shows each episode once.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

TB_FOLDER = "tb"
#: Row keys that are not scalars of the episode (its index, the per-task outcomes of an evaluation).
SKIPPED_KEYS = frozenset({"episode", "tasks"})


def tensorboard_available() -> bool:
    """``torch.utils.tensorboard`` imports (it needs the ``tensorboard`` package)."""
    try:
        import torch.utils.tensorboard  # noqa: F401
    except ImportError:
        return False
    return True


def scalars(row: Mapping[str, Any], prefix: str = "") -> dict[str, float]:
    """The row's finite numeric leaves by slash-joined path: ``{"sysid": {"nll_after": 3.0}}`` → ``{"sysid/nll_after": 3.0}``."""
    out: dict[str, float] = {}
    for key, value in row.items():
        if not prefix and key in SKIPPED_KEYS:
            continue
        tag = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(scalars(value, f"{tag}/"))
        elif isinstance(value, (list, tuple)) and all(isinstance(v, (int, float)) for v in value):
            out.update({f"{tag}/{i}": float(v) for i, v in enumerate(value) if math.isfinite(v)})
        elif isinstance(value, (bool, int, float)) and math.isfinite(value):
            out[tag] = float(value)
    return out


class LiveView:
    """Writes the rows it has not written yet, on each :meth:`write`; a no-op when disabled or unavailable."""

    def __init__(self, run_root: Path, enabled: bool = True) -> None:
        self._writer = None
        self._written = {"train": 0, "eval": 0}
        if enabled and tensorboard_available():
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(log_dir=str(Path(run_root) / TB_FOLDER), purge_step=0)
            weakref.finalize(self, self._writer.close)

    @property
    def active(self) -> bool:
        return self._writer is not None

    def write(self, metrics: Sequence[Mapping[str, Any]], evaluations: Sequence[Mapping[str, Any]]) -> None:
        """The training rows as ``train/…`` and the evaluation rows as ``eval/…``, each at step = its episode."""
        if self._writer is None:
            return
        for stream, rows in (("train", metrics), ("eval", evaluations)):
            for row in rows[self._written[stream] :]:
                for tag, value in scalars(row).items():
                    self._writer.add_scalar(f"{stream}/{tag}", value, global_step=int(row["episode"]))
            self._written[stream] = len(rows)
        self._writer.flush()
