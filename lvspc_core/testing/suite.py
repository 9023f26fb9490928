"""Running the contract checks: which apply to a kind, what one reports, and declared expected failures.

Every check takes one :class:`~lvspc_core.testing.subject.Subject` and is registered for its kind by
``@check(kind)`` (:mod:`lvspc_core.testing.registry`); importing the ``checks_*`` modules here fills that
table. :func:`run_check` runs one check and turns the outcome into a :class:`CheckResult` (PASS, FAIL, XFAIL
or XPASS, following declared expected failures, like scikit-learn's ``_xfail_checks``).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

from lvspc_core.testing import checks_cost, checks_env, checks_model, checks_renderer  # noqa: F401 (they register)
from lvspc_core.testing.registry import Check, registered
from lvspc_core.testing.subject import Subject

Status = Literal["PASS", "FAIL", "XFAIL", "XPASS"]


class ContractError(AssertionError):
    """Raised by ``check_plugin(..., raise_on_failure=True)`` and the pre-flight: lists the failed checks."""


@dataclass(frozen=True)
class CheckResult:
    """The outcome of one check on one component."""

    component: str
    kind: str
    check: str
    status: Status
    message: str = ""
    details: str = ""
    seconds: float = 0.0

    @property
    def id(self) -> str:
        """``<component>-<check>``, the id ``lvspc check`` prints and ``pytest -k`` selects."""
        return f"{self.component.replace('/', '_')}-{self.check}"

    @property
    def failed(self) -> bool:
        return self.status == "FAIL"

    def line(self) -> str:
        text = f"{self.status:<5} {self.id}"
        return f"{text}: {self.message}" if self.message else text


def checks_for(kind: str, quick: bool = False) -> tuple[Check, ...]:
    """Every check that applies to a component of ``kind`` (model, renderer, env, cost), in order; with
    ``quick``, only those the pre-flight runs."""
    return registered(kind, quick)


def xfail_reason(xfail: Mapping[str, str] | None, subject: Subject, check: Check) -> str | None:
    """The declared reason if ``check`` is expected to fail on ``subject``.

    Keys may be a check name (``check_dynamics_finite``: for every component) or a full id
    (``cartpole-check_dynamics_finite``: for that component only).
    """
    if not xfail:
        return None
    name = check.__name__
    return xfail.get(f"{subject.id}-{name}") or xfail.get(name)


def run_check(check: Check, subject: Subject, xfail: Mapping[str, str] | None = None) -> CheckResult:
    """Run one check and report it; an exception other than AssertionError is a failure too (it says which)."""
    reason = xfail_reason(xfail, subject, check)
    start = time.perf_counter()
    message, details = "", ""
    try:
        note = check(subject)
        ok, message = True, note if isinstance(note, str) else ""
    except AssertionError as exc:
        ok, message, details = False, str(exc) or "assertion failed", traceback.format_exc()
    except Exception as exc:  # a crash is a broken contract, reported like one
        ok, message, details = False, f"raised {type(exc).__name__}: {exc}", traceback.format_exc()
    seconds = time.perf_counter() - start
    if reason is not None:
        status: Status = "XPASS" if ok else "XFAIL"
        message = f"expected to fail: {reason}" + (f" ({message})" if message else "")
    else:
        status = "PASS" if ok else "FAIL"
    return CheckResult(subject.name, subject.kind, check.__name__, status, message, details, seconds)


def run_checks(
    subject: Subject, xfail: Mapping[str, str] | None = None, select: str | None = None, quick: bool = False
) -> list[CheckResult]:
    """Every check of the subject's kind (or those whose name contains ``select``; only quick ones with ``quick``)."""
    return [
        run_check(check, subject, xfail)
        for check in checks_for(subject.kind, quick)
        if select is None or select in check.__name__
    ]
