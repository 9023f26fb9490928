"""A run's training episodes D replayed in its env, so every stored decision gets the env's own events.

D keeps ``(μʸ_t, σʸ²_t, u_t)`` per decision, not what happened in the env. Replaying each episode from its reset
seed with the stored actions gives, for every decision ``t``, the frame it read and its info (``infos[t]``), and
every later one, at the cost of the simulation alone (no perception, no MPPI): enough to label decisions by
the env's events, and to run another perception ensemble on the same frames. The replay must end where the
episode ended; one that does not (another env version, a non-deterministic env) is refused, not mislabelled.

Labels over decisions: ``before:E`` (E fires on one of the next ``horizon`` frames, so the action taken at ``t``
is among the last ``horizon`` before it), ``on:E`` (E fired on the frame read), and flags on a numeric info
entry (``slack=tether_extension<0.97``).
"""

from __future__ import annotations

import argparse
import operator
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from lvspc_core.contracts.protocol import outcome
from lvspc_core.trajectory import Trajectory

_COMPARE: dict[str, Callable[[float, float], bool]] = {"<": operator.lt, ">": operator.gt}


@dataclass(frozen=True)
class Flag:
    """A label from a numeric info entry: ``name`` where ``info[key] <op> threshold``."""

    name: str
    key: str
    op: str
    threshold: float

    def __call__(self, info: dict[str, Any]) -> bool:
        if self.key not in info:
            raise ValueError(f"flag {self.name!r}: the env's info has no {self.key!r}; it has {', '.join(sorted(info))}")
        return _COMPARE[self.op](float(info[self.key]), self.threshold)


def parse_flag(text: str) -> Flag:
    """``NAME=KEY<VALUE`` or ``NAME=KEY>VALUE`` → :class:`Flag` (argparse type)."""
    try:
        name, rule = text.split("=", 1)
        op = next(o for o in _COMPARE if o in rule)
        key, value = rule.split(op, 1)
        return Flag(name.strip(), key.strip(), op, float(value))
    except (ValueError, StopIteration):
        raise argparse.ArgumentTypeError(f"--flag {text!r}: give NAME=KEY<VALUE or NAME=KEY>VALUE, e.g. slack=tether_extension<0.97") from None


@dataclass(frozen=True)
class Replayed:
    """One replayed episode: ``infos[t]`` and ``observations[t]`` came with the frame of decision ``t``; the last
    of each after the last decision."""

    infos: list[dict[str, Any]]
    observations: list[np.ndarray]

    @property
    def decisions(self) -> int:
        return len(self.infos) - 1

    def fired(self, event: str) -> np.ndarray:
        """Bool ``[T + 1]``: the event fired on frame t."""
        return np.array([bool(info.get("events", {}).get(event, False)) for info in self.infos])


def before(fired: np.ndarray, horizon: int) -> np.ndarray:
    """Bool ``[T]`` over decisions: the event fires on one of frames ``t + 1 .. t + horizon`` (``fired [T + 1]``)."""
    if horizon < 1:
        raise ValueError(f"horizon {horizon} must be at least 1 decision")
    steps = fired.shape[0] - 1
    out = np.zeros(steps, dtype=bool)
    for frame in np.flatnonzero(fired[1:]) + 1:
        out[max(0, frame - horizon) : frame] = True
    return out


def replay(make_env: Callable[[], Any], data: Sequence[Trajectory], seeds: Sequence[int], max_steps: int) -> list[Replayed]:
    """Each trajectory's actions from its reset seed; :class:`ValueError` naming the episode that does not end
    where it ended (by the runner's rule, :func:`~lvspc_core.contracts.protocol.outcome`: early, or still going although
    D stopped before the time limit)."""
    if len(data) != len(seeds):
        raise ValueError(f"{len(data)} episodes in D but {len(seeds)} reset seeds")
    env = make_env()
    out = []
    try:
        for number, (traj, seed) in enumerate(zip(data, seeds), start=1):
            observation, info = env.reset(seed=seed)
            infos, observations = [info], [observation]
            ended = False
            for t, action in enumerate(np.asarray(traj.u, dtype=np.float64)):
                if ended:
                    raise ValueError(f"episode {number}: the replay ended at decision {t} of {len(traj)}; the env does not reproduce D")
                observation, _, terminated, truncated, info = env.step(action)
                infos.append(info)
                observations.append(observation)
                ended = outcome(info, terminated, truncated) is not None
            if not ended and len(traj) < max_steps:
                raise ValueError(f"episode {number}: the replay is still going after its {len(traj)} decisions; the env does not reproduce D")
            out.append(Replayed(infos, observations))
    finally:
        env.close()
    return out


def labels(episodes: Sequence[Replayed], horizon: int, flags: Sequence[Flag] = ()) -> dict[str, np.ndarray]:
    """Per label, bool ``[Σ T]`` over every decision of the episodes in order: ``before:E`` (within ``horizon``
    decisions of E), ``on:E``, then each flag by its name."""
    names = sorted({name for e in episodes for info in e.infos for name in info.get("events", {})})
    out: dict[str, np.ndarray] = {}
    for name in names:
        out[f"before:{name}"] = np.concatenate([before(e.fired(name), horizon) for e in episodes])
        out[f"on:{name}"] = np.concatenate([e.fired(name)[:-1] for e in episodes])
    for flag in flags:
        out[flag.name] = np.array([flag(info) for e in episodes for info in e.infos[:-1]], dtype=bool)
    return out
