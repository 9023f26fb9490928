"""Checking components found in a :class:`~lvspc_core.contracts.registry.Registry`: by name, with their pairings.

``lvspc check NAME...`` and ``check_plugin(plugin_object)`` go through here: a name is looked up across the
four kinds (a model and a renderer may share a name; a cost is named ``env/model``), each component is checked
with the companions the registry provides (a renderer's model, a cost's model and env), and two checks are
added that only a registry can answer: an env has a renderer with its camera and image spec, and a model and
env given together can be paired (renderer, cost, control size) — the renderer and cost of such a pair are
then checked too, so ``lvspc check cartpole tether`` covers everything ``lvspc run`` would use. With several
models and envs named, each env is paired only with the named models that have a cost for it (an env with
none of them, with every named model, so the missing cost is reported).
"""

from __future__ import annotations

import dataclasses
import difflib
import time
import traceback
from collections.abc import Callable, Iterable, Mapping

from lvspc_core.contracts.registry import LookupFailed, Registry, key_of
from lvspc_core.contracts.specs import KINDS, EnvSpec, Pairing, RendererSpec, Spec, TaskCostSpec, parse_env_id
from lvspc_core.testing.subject import Subject
from lvspc_core.testing.suite import CheckResult, ContractError, checks_for, run_check, run_checks


def resolve(registry: Registry, name: str) -> list[tuple[str, Spec]]:
    """(kind, spec) of every component called ``name`` (an env by name or versioned id); LookupFailed (with
    suggestions) if there is none."""
    found = [(kind, comp.spec) for kind in KINDS if (comp := registry.find(kind, name)) is not None]
    if found:
        return found
    everything = sorted({n for kind in KINDS for n in registry.names(kind)})
    best = difflib.get_close_matches(name, everything, n=1)
    kind = next((k for k in KINDS if best and registry.find(k, best[0]) is not None), "model")
    raise LookupFailed(f"{_lookup_message(registry, kind, name)}\nInstalled components of every kind: {', '.join(everything) or 'none'}")


def _lookup_message(registry: Registry, kind: str, name: str) -> str:
    """The registry's own "not installed, did you mean" message for ``name`` looked up as ``kind``."""
    try:
        registry.get(kind, name)
    except LookupFailed as exc:
        return str(exc)
    return f"{kind} {name!r} is installed"


def subject_from_registry(registry: Registry, spec: Spec, task: Mapping | None = None) -> Subject:
    """The spec with the companions its checks need, taken from the registry (missing ones stay None; a
    cost's env is the version it serves)."""
    model = registry.find("model", spec.model) if isinstance(spec, (RendererSpec, TaskCostSpec)) else None
    env = registry.find("env", spec.env_id) if isinstance(spec, TaskCostSpec) else None
    return Subject(spec, model=model and model.spec, env=env and env.spec, task=task)


def _registry_check(component: str, kind: str, name: str, body: Callable[[], str]) -> CheckResult:
    start = time.perf_counter()
    try:
        message, status, details = body(), "PASS", ""
    except (AssertionError, LookupFailed) as exc:
        message, status, details = str(exc), "FAIL", traceback.format_exc()
    return CheckResult(component, kind, name, status, message, details, time.perf_counter() - start)  # type: ignore[arg-type]


def _declared(result: CheckResult, xfail: Mapping[str, str] | None) -> CheckResult:
    """A registry check's result under the caller's expected failures (keys: check name or id)."""
    reason = (xfail or {}).get(result.id) or (xfail or {}).get(result.check)
    if reason is None:
        return result
    status = "XFAIL" if result.failed else "XPASS"
    message = f"expected to fail: {reason}" + (f" ({result.message})" if result.message else "")
    return dataclasses.replace(result, status=status, message=message)


def check_env_has_renderer(registry: Registry, env: str) -> CheckResult:
    """Some installed renderer shares the env's camera and image spec (so a perception model can be trained)."""

    def body() -> str:
        spec: EnvSpec = registry.env(env)
        matches = sorted(
            c.spec.name
            for c in registry.components["renderer"].values()
            if c.spec.camera == spec.camera and c.spec.image_spec == spec.image_spec
        )
        if not matches:
            raise AssertionError(
                f"no installed renderer has camera {spec.camera!r} and image shape {spec.image_spec.shape}"
            )
        return "renderers: " + ", ".join(matches)

    return _registry_check(parse_env_id(env)[0], "env", "check_env_has_renderer", body)


def check_pairing(registry: Registry, model: str, env: str) -> CheckResult:
    """``--model M --env E`` can be wired: a matching renderer, a cost for the pair, the same control size."""

    def body() -> str:
        pairing = registry.pairing(model, env)
        return f"renderer {pairing.renderer.name}, cost {pairing.cost.id}"

    return _registry_check(f"{parse_env_id(env)[0]}/{model}", "pairing", "check_pairing", body)


def check_registry(
    registry: Registry,
    names: Iterable[str] | None = None,
    xfail: Mapping[str, str] | None = None,
    task: Mapping | None = None,
    select: str | None = None,
) -> list[CheckResult]:
    """Check the named components (all of them when ``names`` is None), plus env and pairing checks."""
    if names is None:
        chosen = [(kind, registry.get(kind, n).spec) for kind in KINDS for n in registry.names(kind)]
    else:
        chosen = [found for name in names for found in resolve(registry, name)]
    results: list[CheckResult] = []
    seen: set[tuple[str, str]] = set()
    for kind, spec in chosen:
        if (kind, key_of(spec)) in seen:
            continue
        seen.add((kind, key_of(spec)))
        results += run_checks(subject_from_registry(registry, spec, task), xfail=xfail, select=select)
        if kind == "env" and (select is None or select in "check_env_has_renderer"):
            results.append(_declared(check_env_has_renderer(registry, key_of(spec)), xfail))
    models = [spec.name for kind, spec in chosen if kind == "model"]
    envs = [spec for kind, spec in chosen if kind == "env"]
    for env_spec in envs:
        costed = [m for m in models if f"{key_of(env_spec)}/{m}" in registry.components["cost"]]
        # Only pairs a cost was written for; named components with no cost among them are still paired, so
        # `lvspc check MODEL ENV` says which part is missing (checking everything: only the costed pairs).
        for model in costed if costed or names is None else models:
            env = key_of(env_spec)
            paired = check_pairing(registry, model, env)
            if select is None or select in "check_pairing":
                results.append(_declared(paired, xfail))
            if paired.failed:
                continue
            pairing = registry.pairing(model, env)  # and the renderer and cost the pair would run with
            for kind, spec in (("renderer", pairing.renderer), ("cost", pairing.cost)):
                if (kind, key_of(spec)) not in seen:
                    seen.add((kind, key_of(spec)))
                    results += run_checks(subject_from_registry(registry, spec, task), xfail=xfail, select=select)
    return results


def run_quick_checks(pairing: Pairing) -> list[CheckResult]:
    """The quick checks of a run's model, renderer, env and cost, in that order; the first failure raises.

    ``lvspc run`` calls this before it trains anything, so a broken component stops the run at once with the
    check's message, not an hour later. Returns the results when every quick check passes; otherwise raises
    :class:`ContractError` whose message is one line: the failed check's and the command that runs every check.
    """
    model, env = pairing.model, pairing.env
    subjects: list[Subject] = [
        Subject(model),
        Subject(pairing.renderer, model=model),
        Subject(env),
        Subject(pairing.cost, model=model, env=env),
    ]
    results: list[CheckResult] = []
    for subject in subjects:
        for check in checks_for(subject.kind, quick=True):
            result = run_check(check, subject)
            results.append(result)
            if result.failed:
                first = result.line().splitlines()[0]  # under pytest, assertion rewriting adds lines
                raise ContractError(f"{first} (`lvspc check {model.name} {env.id}` runs every contract check)")
    return results
