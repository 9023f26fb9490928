"""Running the contract checks: what a check receives, what it reports, and how checks are selected.

A check is a plain function that raises ``AssertionError`` (with a message saying what is wrong) when the
component breaks the contract; it may return a short note (a string) that is reported with its PASS. Its arguments depend on the component's kind, because some contracts need a
second component to be testable:

* model:    ``check(model: SimpleModel)``
* renderer: ``check(renderer: RendererSpec, model: SimpleModel)`` — the model supplies the states to draw;
* env:      ``check(env: EnvSpec)``;
* cost:     ``check(cost: TaskCostSpec, model: SimpleModel, task: Mapping)`` — the model sizes z, the task
  (normally the env's first test task) parameterizes the cost.

:class:`Subject` bundles a component with what its checks need, :func:`run_check` runs one check on it and
turns the outcome into a :class:`CheckResult` (PASS, FAIL, XFAIL or XPASS, following declared expected
failures, like scikit-learn's ``_xfail_checks``).
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

from lvspc_core.specs import EnvSpec, RendererSpec, SimpleModel, Spec, TaskCostSpec, kind_of

Status = Literal["PASS", "FAIL", "XFAIL", "XPASS"]
Check = Callable[..., "str | None"]


class ContractError(AssertionError):
    """Raised by ``check_plugin(..., raise_on_failure=True)``: lists every failed check and why."""


@dataclass(frozen=True)
class Subject:
    """One component under test plus the companions its kind's checks need (see the module docstring)."""

    spec: Spec
    model: SimpleModel | None = None
    env: EnvSpec | None = None
    task: Mapping[str, Any] | None = None

    @property
    def kind(self) -> str:
        return kind_of(self.spec)

    @property
    def name(self) -> str:
        return self.spec.name

    @property
    def id(self) -> str:
        """A pytest-friendly name: ``toy_track/toy_integrator`` becomes ``toy_track_toy_integrator``."""
        return self.name.replace("/", "_")

    def arguments(self) -> tuple[Any, ...]:
        """The positional arguments of this subject's checks; raises AssertionError if a companion is missing."""
        kind = self.kind
        if kind in ("model", "env"):
            return (self.spec,)
        if kind == "renderer":
            assert isinstance(self.spec, RendererSpec)
            if self.model is None:
                raise AssertionError(f"renderer {self.name!r} needs its model {self.spec.model!r} to be checked")
            if self.model.name != self.spec.model:
                raise AssertionError(
                    f"renderer {self.name!r} draws model {self.spec.model!r}, but model {self.model.name!r} was given"
                )
            return (self.spec, self.model)
        assert isinstance(self.spec, TaskCostSpec)
        if self.model is None:
            raise AssertionError(f"cost {self.name!r} needs its model {self.spec.model!r} to be checked")
        if self.model.name != self.spec.model:
            raise AssertionError(
                f"cost {self.name!r} is for model {self.spec.model!r}, but model {self.model.name!r} was given"
            )
        return (self.spec, self.model, self.resolve_task())

    def resolve_task(self) -> Mapping[str, Any]:
        """The given task, else the first test task of the given env (built, asked, closed)."""
        if self.task is not None:
            return self.task
        if self.env is None:
            raise AssertionError(f"cost {self.name!r} needs a task, or its env {self.spec.env!r}, to be checked")
        env = self.env.factory()
        try:
            tasks = env.test_tasks()
        finally:
            env.close()
        if not tasks:
            raise AssertionError(f"env {self.env.name!r} has no test tasks to build cost {self.name!r} with")
        return tasks[0]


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


def checks_for(kind: str) -> tuple[Check, ...]:
    """Every check that applies to a component of ``kind`` (model, renderer, env, cost), in order."""
    from lvspc_core.testing import checks_cost, checks_env, checks_model, checks_renderer

    table: dict[str, tuple[Check, ...]] = {
        "model": checks_model.CHECKS,
        "renderer": checks_renderer.CHECKS,
        "env": checks_env.CHECKS,
        "cost": checks_cost.CHECKS,
    }
    if kind not in table:
        raise ValueError(f"unknown component kind {kind!r}; kinds are {sorted(table)}")
    return table[kind]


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
        note = check(*subject.arguments())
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


def run_checks(subject: Subject, xfail: Mapping[str, str] | None = None, select: str | None = None) -> list[CheckResult]:
    """Every check of the subject's kind (or those whose name contains ``select``)."""
    return [
        run_check(check, subject, xfail)
        for check in checks_for(subject.kind)
        if select is None or select in check.__name__
    ]
