"""Plugin discovery and lookup.

:func:`load_plugins` walks the entry points of group ``lvspc`` once, when asked (never at import), and
registers each with a fresh :class:`pluggy.PluginManager`. Each entry point's failure (import error, a
misspelt or mis-signed hook, a hook returning something that is not a valid spec) is caught and recorded as
a :class:`LoadFailure` naming the distribution, its version and the entry point, and the other plugins
still load. In strict mode (``strict=True`` or ``LVSPC_STRICT_PLUGINS=1``) the first failure is raised.
"""

from __future__ import annotations

import difflib
import importlib.metadata as md
import os
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from lvspc_core import hookspecs
from lvspc_core.specs import (
    REGISTRY_KINDS,
    REGISTRY_TYPES,
    BaselineSpec,
    EnvSpec,
    Pairing,
    RendererSpec,
    SimpleModel,
    SpecError,
    TaskCostSpec,
)

ENTRY_POINT_GROUP = "lvspc"
STRICT_ENV_VAR = "LVSPC_STRICT_PLUGINS"

#: hook name → component kind it registers
HOOK_KINDS: dict[str, str] = {
    "lvspc_register_models": "model",
    "lvspc_register_renderers": "renderer",
    "lvspc_register_envs": "env",
    "lvspc_register_costs": "cost",
    "lvspc_register_baselines": "baseline",
}


class PluginLoadError(RuntimeError):
    """A plugin could not be loaded; the message names the plugin and what went wrong."""


class LookupFailed(LookupError):
    """A component name is not installed; the message lists what is, and suggests the closest name."""


@dataclass(frozen=True)
class Provider:
    """Where a plugin comes from: the distribution (package) and entry point that provide it."""

    plugin: str
    distribution: str
    version: str
    entry_point: str

    def describe(self) -> str:
        return f"{self.distribution} {self.version} (entry point {self.entry_point!r})"


@dataclass(frozen=True)
class LoadFailure:
    provider: Provider
    error: str
    details: str

    def describe(self) -> str:
        return f"plugin {self.provider.plugin!r} from {self.provider.describe()} failed to load: {self.error}"


@dataclass(frozen=True)
class Component:
    """One registered component and the plugin that provided it."""

    kind: str
    name: str
    spec: Any
    provider: Provider


@dataclass
class Registry:
    """The loaded plugins: components by kind and name, and the failures met while loading."""

    manager: pluggy.PluginManager
    components: dict[str, dict[str, Component]] = field(default_factory=lambda: {k: {} for k in REGISTRY_KINDS})
    failures: list[LoadFailure] = field(default_factory=list)

    # ----------------------------------------------------------------------------------- lookup
    def names(self, kind: str) -> list[str]:
        return sorted(self.components[kind])

    def get(self, kind: str, name: str) -> Component:
        if kind not in self.components:
            raise LookupFailed(f"unknown component kind {kind!r}; kinds are {list(REGISTRY_KINDS)}")
        table = self.components[kind]
        if name in table:
            return table[name]
        installed = sorted(table)
        hint = difflib.get_close_matches(name, installed, n=1)
        lines = [f"no {kind} named {name!r} is installed."]
        if hint:
            lines[0] += f" Did you mean {hint[0]}?"
        if installed:
            lines.append(f"Installed {kind}s:")
            lines += [f"  {n:<16} from {table[n].provider.describe()}" for n in installed]
        else:
            lines.append(f"No {kind} is installed: install a plugin package that provides one.")
        if self.failures:
            lines.append("Plugins that failed to load (run `lvspc plugins` for details):")
            lines += [f"  {f.describe()}" for f in self.failures]
        raise LookupFailed("\n".join(lines))

    def model(self, name: str) -> SimpleModel:
        return self.get("model", name).spec

    def env(self, name: str) -> EnvSpec:
        return self.get("env", name).spec

    def renderer(self, name: str) -> RendererSpec:
        return self.get("renderer", name).spec

    def cost(self, env: str, model: str) -> TaskCostSpec:
        return self.get("cost", f"{env}/{model}").spec

    def baseline(self, name: str) -> BaselineSpec:
        return self.get("baseline", name).spec

    def renderer_for(self, model: str, env: str) -> RendererSpec:
        """The renderer of ``model`` whose camera and image spec match those of ``env``."""
        env_spec = self.env(env)
        self.model(model)
        candidates = [c.spec for c in self.components["renderer"].values() if c.spec.model == model]
        matches = [
            r for r in candidates if r.camera == env_spec.camera and r.image_spec == env_spec.image_spec
        ]
        if matches:
            return sorted(matches, key=lambda r: r.name)[0]
        seen = ", ".join(f"{r.name} (camera {r.camera!r}, {r.image_spec.shape})" for r in candidates) or "none"
        raise LookupFailed(
            f"no renderer of model {model!r} matches env {env!r} (camera {env_spec.camera!r}, image "
            f"{env_spec.image_spec.shape}). Renderers of {model!r}: {seen}."
        )

    def pairing(self, model: str, env: str) -> Pairing:
        """Everything ``--model M --env E`` needs, or a LookupFailed that says what is missing."""
        model_spec = self.model(model)
        env_spec = self.env(env)
        renderer = self.renderer_for(model, env)
        cost = self.cost(env, model)
        if env_spec.control_dim != model_spec.control_dim:
            raise LookupFailed(
                f"env {env!r} takes {env_spec.control_dim} controls but model {model!r} has "
                f"{model_spec.control_dim}: they cannot be paired"
            )
        providers = {
            "model": self.get("model", model).provider.describe(),
            "env": self.get("env", env).provider.describe(),
            "renderer": self.get("renderer", renderer.name).provider.describe(),
            "cost": self.get("cost", cost.name).provider.describe(),
        }
        return Pairing(model_spec, renderer, env_spec, cost, providers)

    def versions(self) -> dict[str, str]:
        """distribution → version of every plugin that contributed a component."""
        out = {}
        for table in self.components.values():
            for comp in table.values():
                out[comp.provider.distribution] = comp.provider.version
        return dict(sorted(out.items()))

    # ----------------------------------------------------------------------------------- registration
    def register(self, plugin: object, provider: Provider) -> None:
        """Register one plugin object; on any failure leave the registry as it was and raise."""
        name = provider.plugin
        try:
            self.manager.register(plugin, name=name)
        except (ValueError, pluggy.PluginValidationError) as exc:
            raise PluginLoadError(f"plugin {name!r}: {exc}") from exc
        try:
            try:
                self.manager.check_pending()
            except pluggy.PluginValidationError as exc:  # a misspelt hook: name the plugin, not its repr
                raise PluginLoadError(f"plugin {name!r}: {exc}") from exc
            collected = self._collect(plugin, provider)
        except Exception:
            self.manager.unregister(plugin)
            raise
        for comp in collected:
            self.components[comp.kind][comp.name] = comp

    def _collect(self, plugin: object, provider: Provider) -> list[Component]:
        found: list[Component] = []
        for hook_name, kind in HOOK_KINDS.items():
            impl = getattr(plugin, hook_name, None)
            if impl is None:
                continue
            try:
                result = impl()
            except Exception as exc:
                raise PluginLoadError(f"plugin {provider.plugin!r}: hook {hook_name} raised {exc!r}") from exc
            if not isinstance(result, (list, tuple)):
                raise PluginLoadError(
                    f"plugin {provider.plugin!r}: hook {hook_name} must return a list of "
                    f"{REGISTRY_TYPES[kind].__name__}, got {type(result).__name__}"
                )
            for item in result:
                if not isinstance(item, REGISTRY_TYPES[kind]):
                    raise PluginLoadError(
                        f"plugin {provider.plugin!r}: hook {hook_name} returned a {type(item).__name__}; "
                        f"expected lvspc_core.specs.{REGISTRY_TYPES[kind].__name__}"
                    )
                name = item.name
                clash = self.components[kind].get(name) or next(
                    (c for c in found if c.kind == kind and c.name == name), None
                )
                if clash is not None:
                    raise PluginLoadError(
                        f"plugin {provider.plugin!r}: {kind} {name!r} is already provided by "
                        f"{clash.provider.describe()}"
                    )
                found.append(Component(kind, name, item, provider))
        return found


def new_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    return pm


def strict_from_env() -> bool:
    return os.environ.get(STRICT_ENV_VAR, "").strip().lower() in {"1", "true", "yes", "on"}


def _provider(ep: md.EntryPoint) -> Provider:
    dist = ep.dist
    return Provider(
        plugin=ep.name,
        distribution=dist.metadata["Name"] if dist is not None else "(unknown distribution)",
        version=dist.version if dist is not None else "?",
        entry_point=f"{ep.name} = {ep.value}",
    )


def load_plugins(
    strict: bool | None = None,
    entry_points: Iterable[md.EntryPoint] | None = None,
    extra: Iterable[tuple[object, Provider]] = (),
) -> Registry:
    """Discover and register every ``lvspc`` entry point (plus ``extra`` plugin objects, for tests).

    Failures are recorded in ``Registry.failures``; with ``strict`` (default: ``$LVSPC_STRICT_PLUGINS``)
    the first one raises :class:`PluginLoadError`.
    """
    strict = strict_from_env() if strict is None else strict
    registry = Registry(new_manager())
    eps = md.entry_points(group=ENTRY_POINT_GROUP) if entry_points is None else entry_points
    for ep in sorted(eps, key=lambda e: e.name):
        provider = _provider(ep)
        try:
            plugin = ep.load()
            registry.register(plugin, provider)
        except Exception as exc:
            failure = LoadFailure(provider, _one_line(exc), traceback.format_exc())
            if strict:
                raise PluginLoadError(failure.describe()) from exc
            registry.failures.append(failure)
    for plugin, provider in extra:
        registry.register(plugin, provider)
    return registry


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, (PluginLoadError, SpecError)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
