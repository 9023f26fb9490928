"""The two ways to run the contract suite from code: :func:`check_plugin` and :func:`parametrize_with_checks`."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from typing import Any

from lvspc_core.contracts.registry import Component, Provider, Registry, load_plugins
from lvspc_core.contracts.specs import SPEC_TYPES, EnvSpec, RendererSpec, SimpleModel, Spec, TaskCostSpec
from lvspc_core.testing.registry import Check
from lvspc_core.testing.selection import check_registry, subject_from_registry
from lvspc_core.testing.subject import Subject
from lvspc_core.testing.suite import CheckResult, ContractError, checks_for, run_checks, xfail_reason


def _is_spec(obj: object) -> bool:
    return isinstance(obj, tuple(SPEC_TYPES.values()))


def _subject(
    spec: Spec,
    model: SimpleModel | None,
    env: EnvSpec | None,
    task: Mapping[str, Any] | None,
    registry: Registry | None,
) -> Subject:
    found = subject_from_registry(registry, spec, task) if registry is not None else Subject(spec, task=task)
    subject = Subject(spec, model=model or found.model, env=env or found.env, task=task)
    if isinstance(spec, (RendererSpec, TaskCostSpec)) and subject.model is None:
        raise ValueError(f"checking {spec.name!r} needs its model {spec.model!r}: pass model=... or registry=...")
    if isinstance(spec, TaskCostSpec) and subject.task is None and subject.env is None:
        raise ValueError(f"checking cost {spec.name!r} needs a task: pass task=..., env=... or registry=...")
    return subject


def plugin_registry(plugin: object, name: str | None = None) -> Registry:
    """A registry holding only ``plugin`` (no installed entry points), as if it were installed alone."""
    label = name or getattr(plugin, "__name__", None) or type(plugin).__name__
    provider = Provider(plugin=str(label), distribution=f"(unregistered {label})", version="0", entry_point="(none)")
    return load_plugins(strict=True, entry_points=[], extra=[(plugin, provider)])


def check_plugin(
    component: object,
    *,
    model: SimpleModel | None = None,
    env: EnvSpec | None = None,
    task: Mapping[str, Any] | None = None,
    registry: Registry | None = None,
    xfail: Mapping[str, str] | None = None,
    select: str | None = None,
    raise_on_failure: bool = False,
) -> list[CheckResult]:
    """Run every contract check that applies to ``component`` and return one result per check.

    ``component`` may be a spec (``SimpleModel``, ``RendererSpec``, ``EnvSpec``, ``TaskCostSpec``), a registry
    :class:`~lvspc_core.contracts.registry.Component`, or a plugin object (a module or instance with ``@hookimpl``
    functions): then every component it registers is checked, plus its env/renderer and model/env pairings.
    A renderer needs its model and a cost needs its model and a task (or the env, whose first test task is
    used): pass them, or a ``registry`` to take them from. ``xfail`` maps check names or ids to the reason
    they are expected to fail. With ``raise_on_failure`` a failed check raises :class:`ContractError`.
    """
    if isinstance(component, Component):
        component = component.spec
    if _is_spec(component):
        results = run_checks(_subject(component, model, env, task, registry), xfail=xfail, select=select)  # type: ignore[arg-type]
    else:
        own = plugin_registry(component)
        names = [n for kind in ("model", "renderer", "env", "cost") for n in own.names(kind)]
        if not names:
            raise ValueError(f"{component!r} is neither a spec nor a plugin that registers any component")
        if registry is not None:  # let the plugin's renderers and costs find models installed elsewhere
            for kind, table in registry.components.items():
                for name, comp in table.items():
                    own.components[kind].setdefault(name, comp)
        results = check_registry(own, names, xfail=xfail, task=task, select=select)
    if raise_on_failure:
        failed = [r for r in results if r.failed]
        if failed:
            raise ContractError("contract checks failed:\n" + "\n".join(r.line() for r in failed))
    return results


class BoundCheck:
    """One check, callable on a :class:`Subject`; what ``parametrize_with_checks`` hands to the test."""

    def __init__(self, check: Check) -> None:
        self.check = check
        self.__name__ = check.__name__

    def __call__(self, subject: Subject) -> None:
        self.check(subject)

    def __repr__(self) -> str:
        return self.__name__


def _as_subject(item: object) -> Subject:
    """A spec, a Subject, or a tuple (spec, companions...) whose companions are a model, an env and/or a task."""
    if isinstance(item, Subject):
        return item
    if _is_spec(item):
        return Subject(item)  # type: ignore[arg-type]
    if isinstance(item, tuple) and item and _is_spec(item[0]):
        model = next((x for x in item[1:] if isinstance(x, SimpleModel)), None)
        env = next((x for x in item[1:] if isinstance(x, EnvSpec)), None)
        task = next((x for x in item[1:] if isinstance(x, Mapping)), None)
        return _subject(item[0], model, env, task, None)
    raise TypeError(f"parametrize_with_checks takes specs or (spec, model[, env | task]) tuples, got {item!r}")


def parametrize_with_checks(items: Sequence[object] | Iterable[object], xfail: Mapping[str, str] | None = None) -> Any:
    """A ``pytest.mark.parametrize`` over (subject, check) pairs, with ids ``<component>-<check>``.

    ::

        @parametrize_with_checks([toy_model(), (toy_renderer_spec(), toy_model())])
        def test_contract(subject, check):
            check(subject)

    Each pair is its own test (``pytest -k check_dynamics_finite``). Renderers are given as
    ``(renderer_spec, model_spec)``, costs as ``(cost_spec, model_spec, env_spec_or_task)``. ``xfail`` maps
    check names or ids to a reason; those tests are marked ``xfail``.
    """
    import pytest

    params = []
    for item in items:
        subject = _as_subject(item)
        for check in checks_for(subject.kind):
            reason = xfail_reason(xfail, subject, check)
            marks = [pytest.mark.xfail(reason=reason, strict=False)] if reason else []
            params.append(pytest.param(subject, BoundCheck(check), id=f"{subject.id}-{check.__name__}", marks=marks))
    return pytest.mark.parametrize(("subject", "check"), params)
