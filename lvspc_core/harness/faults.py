"""Fault injection at the named write points of a run, so that tests can kill it exactly where a crash hurts.

``LVSPC_FAULT=ACTION:POINT:N`` makes the process that passes write point ``POINT`` for the ``N``-th time
(counted in that process) act right after that write:

* ``kill`` sends itself SIGKILL: no cleanup, no ``finally``, as ``kill -9`` or a lost machine would;
* ``stop`` sends itself SIGSTOP: the test then kills what it wants (say, the sweep's parent) and sends
  SIGCONT or SIGKILL, instead of sleeping and hoping the process is where it should be.

A crash *during* a write is the same as one after the previous point: every file is replaced atomically.
Unset (the normal case), a write point costs one environment lookup.
"""

from __future__ import annotations

import functools
import os
import signal
from collections import Counter
from dataclasses import dataclass
from typing import Literal

from lvspc_core.config import ConfigError

ENV = "LVSPC_FAULT"

#: Every write point, in the order a run passes them. ``sweep`` is the sweep parent's ``sweep.json``.
WRITE_POINTS: tuple[str, ...] = (
    "config",  # config.json and plugins.json, before perception
    "frames",  # episodes/episode-NNNN.npz of a recorded episode
    "pretrain",  # pretrain.jsonl of a pre-trained baseline
    "metrics",
    "evaluations",
    "timings",
    "plot",  # success.png
    "state",  # state.safetensors: the commit of an episode
    "summary",
    "sweep",
)

Action = Literal["kill", "stop"]
_SIGNALS: dict[str, signal.Signals] = {"kill": signal.SIGKILL, "stop": signal.SIGSTOP}


class FaultSpecError(ConfigError):
    """``LVSPC_FAULT`` does not say ACTION:POINT:N."""


@dataclass(frozen=True)
class Fault:
    action: Action
    point: str
    count: int


@functools.cache
def parse_fault(text: str) -> Fault:
    """``"kill:state:2"`` → Fault("kill", "state", 2); anything else is a :class:`FaultSpecError` saying why."""
    action, point, count = (text.split(":") + ["", "", ""])[:3]
    usage = f"{ENV}={text!r}: write it as ACTION:POINT:N with ACTION kill or stop, POINT one of {list(WRITE_POINTS)}, N ≥ 1"
    if text.count(":") != 2 or action not in _SIGNALS or point not in WRITE_POINTS or not count.isdigit() or int(count) < 1:
        raise FaultSpecError(usage)
    return Fault(action, point, int(count))  # type: ignore[arg-type]


def armed() -> Fault | None:
    """The fault ``LVSPC_FAULT`` asks for, or None (a bad value is refused here, before a run starts)."""
    text = os.environ.get(ENV, "")
    return parse_fault(text) if text else None


_passes: Counter[str] = Counter()


def write_point(name: str) -> None:
    """Mark that the write ``name`` (one of :data:`WRITE_POINTS`) has completed; act if a fault is armed there."""
    if name not in WRITE_POINTS:
        raise ValueError(f"unknown write point {name!r}; add it to lvspc_core.harness.faults.WRITE_POINTS")
    fault = armed()
    if fault is None or fault.point != name:
        return
    _passes[name] += 1
    if _passes[name] == fault.count:
        act(fault)


def act(fault: Fault) -> None:
    """Signal this process as ``fault`` says (a test that cannot spare a subprocess replaces this)."""
    os.kill(os.getpid(), _SIGNALS[fault.action])
