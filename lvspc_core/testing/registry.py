"""The table of contract checks, filled by ``@check(kind)`` where each check is defined.

A leaf module: the ``checks_*`` modules import it to register their checks, and :mod:`lvspc_core.testing.suite`
imports those modules and reads the table, so nothing imports back up (scikit-learn's estimator checks are
a plain list; a decorator keeps each check's kind and speed next to its definition).

A check is a plain function of one :class:`~lvspc_core.testing.subject.Subject` that raises ``AssertionError``
(with a message saying what is wrong) when the component breaks the contract; it may return a short note that
is reported with its PASS. ``quick`` marks the checks that are cheap and catch a component that would stop a
run (shapes, dtypes, finiteness, the API): the pre-flight of ``lvspc run`` runs those.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, TypeVar

from lvspc_core.contracts.specs import KINDS
from lvspc_core.testing.subject import Subject

Check = Callable[[Subject[Any]], "str | None"]
F = TypeVar("F", bound=Callable[..., Any])


@dataclass(frozen=True)
class Registered:
    kind: str
    function: Check
    quick: bool


_TABLE: dict[str, list[Registered]] = {kind: [] for kind in KINDS}


def check(kind: str, *, quick: bool = False) -> Callable[[F], F]:
    """Register the decorated function as a contract check of components of ``kind``, in definition order."""
    if kind not in _TABLE:
        raise ValueError(f"unknown component kind {kind!r}; kinds are {list(KINDS)}")

    def register(function: F) -> F:
        table = _TABLE[kind]
        entry = Registered(kind, function, quick)
        key = (function.__module__, function.__qualname__)
        same = [i for i, r in enumerate(table) if (r.function.__module__, r.function.__qualname__) == key]
        if same:  # the module was imported again (importlib.reload): replace, do not repeat
            table[same[0]] = entry
        else:
            table.append(entry)
        return function

    return register


def registered(kind: str, quick: bool = False) -> tuple[Check, ...]:
    """The checks registered for ``kind`` (only the quick ones with ``quick``), in definition order."""
    if kind not in _TABLE:
        raise ValueError(f"unknown component kind {kind!r}; kinds are {list(KINDS)}")
    return tuple(r.function for r in _TABLE[kind] if r.quick or not quick)
