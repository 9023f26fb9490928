"""Plugin discovery and lookup.

:func:`load_plugins` walks the entry points of group ``lvspc`` once, when asked (never at import), and
registers each with a fresh :class:`pluggy.PluginManager`. Failures are caught and recorded as a
:class:`LoadFailure` naming the distribution, its version and the entry point, and everything else still
loads: a plugin that cannot be imported or has a misspelt or mis-signed hook is left out whole; a hook that
raises or returns something that is not a valid spec drops that hook's components only, and the failure
names the hook. In strict mode (``strict=True`` or ``LVSPC_STRICT_PLUGINS=1``) the first failure is raised.

Envs are registered under their versioned id (``tether-v1``), costs under their env's (``tether-v2/cartpole``); a
bare env name means the latest installed version.
Factories named as ``"module:attr"`` strings are labelled with their plugin here and imported on first use.
"""

from __future__ import annotations

import dataclasses
import difflib
import importlib.metadata as md
import os
import traceback
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import pluggy

from lvspc_core.contracts import hookspecs
from lvspc_core.contracts.specs import (
    REGISTRY_KINDS,
    REGISTRY_TYPES,
    BaselineSpec,
    EnvSpec,
    LazyFactory,
    Pairing,
    RendererSpec,
    SimpleModel,
    SpecError,
    TaskCostSpec,
    cost_id,
    parse_env_id,
)

ENTRY_POINT_GROUP = "lvspc"
STRICT_ENV_VAR = "LVSPC_STRICT_PLUGINS"
#: ``NAME=DISTRIBUTION[,NAME=DISTRIBUTION...]``: which distribution provides a component two of them register.
PREFER_ENV_VAR = "LVSPC_PREFER"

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
    """One thing that did not load: a whole plugin (``hook`` is None) or one hook's components."""

    provider: Provider
    error: str
    details: str
    hook: str | None = None

    def describe(self) -> str:
        where = f"plugin {self.provider.plugin!r} from {self.provider.describe()}"
        if self.hook is None:
            return f"{where} failed to load: {self.error}"
        return f"{where}: {self.error}; the components of {self.hook} were not registered"


@dataclass(frozen=True)
class Component:
    """One registered component and the plugin that provided it."""

    kind: str
    name: str
    spec: Any
    provider: Provider

    @property
    def key(self) -> str:
        """What the registry files it under: the name, or an env's versioned id (``tether-v1``)."""
        return key_of(self.spec)


@dataclass
class Registry:
    """The loaded plugins: components by kind and name, and the failures met while loading."""

    manager: pluggy.PluginManager
    components: dict[str, dict[str, Component]] = field(default_factory=lambda: {k: {} for k in REGISTRY_KINDS})
    failures: list[LoadFailure] = field(default_factory=list)
    #: (kind, key) → every component registered under it, when more than one distribution provides it
    collisions: dict[tuple[str, str], list[Component]] = field(default_factory=dict)
    #: key → the distribution chosen for it where two provide it (``$LVSPC_PREFER``)
    prefer: dict[str, str] = field(default_factory=dict)

    # ----------------------------------------------------------------------------------- lookup
    def names(self, kind: str) -> list[str]:
        """The keys of ``kind``: component names, and versioned ids (``tether-v1``) for envs."""
        return sorted(self.components[kind])

    def find(self, kind: str, name: str) -> Component | None:
        """The component ``name`` names, or None; a bare name of a versioned kind means its latest version (an env's
        ``tether``, a cost's ``tether/cartpole``).

        A name two distributions provide is :class:`LookupFailed` naming both, unless ``prefer`` picks one.
        """
        table = self.components.get(kind, {})
        if name in table:
            return self._chosen(kind, name)
        versions = self._versions(kind, name)
        return self._chosen(kind, versions[-1].key) if versions else None

    def _chosen(self, kind: str, key: str) -> Component:
        rivals = self.collisions.get((kind, key))
        if rivals is None:
            return self.components[kind][key]
        pinned = [c for c in rivals if c.provider.distribution == self.prefer.get(key)]
        if pinned:
            return pinned[0]
        dists = [c.provider.distribution for c in rivals]
        raise LookupFailed(
            f"{kind} {key!r} is provided by both {' and '.join(f'{c.provider.distribution} {c.provider.version}' for c in rivals)}; "
            f"choose one with {PREFER_ENV_VAR}={key}={dists[-1]} (or uninstall the other)"
        )

    def check_collisions(self) -> None:
        """:class:`LookupFailed` for the first name two distributions provide that ``prefer`` leaves open."""
        for kind, key in self.collisions:
            self._chosen(kind, key)

    def _versions(self, kind: str, bare: str) -> list[Component]:
        """The versioned components ``bare`` names without a version, oldest first: an env's versions for
        ``tether``, a cost's for ``tether/cartpole`` (none for unversioned kinds)."""
        table = self.components.get(kind, {}).values()
        if kind == "env":
            return sorted((c for c in table if c.spec.name == bare and c.key != bare), key=lambda c: c.spec.version)
        if kind == "cost":
            env, _, name = bare.partition("/")
            found = [c for c in table if (c.spec.env, c.spec.name) == (env, name) and c.key != bare]
            return sorted(found, key=lambda c: c.spec.env_version)
        return []

    def get(self, kind: str, name: str) -> Component:
        if kind not in self.components:
            raise LookupFailed(f"unknown component kind {kind!r}; kinds are {list(REGISTRY_KINDS)}")
        found = self.find(kind, name)
        if found is not None:
            return found
        table = self.components[kind]
        installed = sorted(table)
        lines = [f"no {kind} named {name!r} is installed."]
        bare, version = parse_env_id(name)
        same = self._versions(kind, bare) if version is not None else []
        if same:
            lines[0] += f" Installed versions of {bare}: {', '.join(c.key for c in same)} (a bare {bare!r} means the latest)."
        else:
            candidates = sorted({*installed, *(c.spec.name for c in table.values())})
            hint = difflib.get_close_matches(bare, candidates, n=1)
            if hint:
                lines[0] += f" Did you mean {hint[0]}?"
        if self.failures:  # before the list, so that the one line the command prints names them early
            broken = sorted({f"{f.provider.distribution} {f.provider.version}" for f in self.failures})
            lines.append(f"Plugins that failed to load (`lvspc plugins` for details): {', '.join(broken)}")
        if installed:
            lines.append(f"Installed {kind}s:")
            lines += [f"  {n:<16} from {table[n].provider.describe()}" for n in installed]
        else:
            lines.append(f"No {kind} is installed: install a plugin package that provides one.")
        raise LookupFailed("\n".join(lines))

    def model(self, name: str) -> SimpleModel:
        return self.get("model", name).spec

    def env(self, name: str) -> EnvSpec:
        return self.get("env", name).spec

    def renderer(self, name: str) -> RendererSpec:
        return self.get("renderer", name).spec

    def cost(self, env: str, model: str, name: str | None = None, option: str = "--cost") -> TaskCostSpec:
        """The cost ``name`` (None: the model's own, its default cost) of ``env`` (a versioned id, or a bare name:
        the latest version) for ``model``; LookupFailed, in one line naming the costs there are and the command
        line ``option`` that chooses one, if none."""
        env_spec = self.env(env)
        wanted = name or model
        found = self.components["cost"].get(cost_id(env_spec.name, env_spec.version, wanted))
        if found is not None and found.spec.model == model:
            return found.spec
        there = sorted(
            c.spec.name for c in self.components["cost"].values() if c.spec.env_id == env_spec.id and c.spec.model == model
        )
        raise LookupFailed(
            f"no cost named '{env_spec.name}/{wanted}' is installed for env {env_spec.id} and model {model!r}; "
            f"its costs: {', '.join(there) or 'none'} (choose one with {option} NAME)"
        )

    def baseline(self, name: str) -> BaselineSpec:
        return self.get("baseline", name).spec

    def renderer_for(self, model: str, env: str) -> RendererSpec:
        """The renderer of ``model`` whose camera and image spec match those of ``env``."""
        env_spec = self.env(env)
        self.model(model)
        candidates = [self._chosen("renderer", key).spec for key, c in self.components["renderer"].items() if c.spec.model == model]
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

    def pairing(self, model: str, env: str, cost: str | None = None, cost_option: str = "--cost") -> Pairing:
        """Everything ``--model M --env E [--cost C]`` needs, or a LookupFailed that says what is missing.

        ``env`` is a versioned id or a bare name (the latest version); ``Pairing.env.id`` says which it was and
        ``Pairing.cost.id`` which cost of that version (``cost``: its name; None: the model's own).
        """
        model_spec = self.model(model)
        env_spec = self.env(env)
        renderer = self.renderer_for(model, env_spec.id)
        cost_spec = self.cost(env_spec.id, model, cost, cost_option)
        if env_spec.control_dim != model_spec.control_dim:
            raise LookupFailed(
                f"env {env!r} takes {env_spec.control_dim} controls but model {model!r} has "
                f"{model_spec.control_dim}: they cannot be paired"
            )
        outside = [i for i in cost_spec.sigma_entries or () if i >= model_spec.state_dim]
        if outside:
            raise LookupFailed(
                f"cost {cost_spec.id} reads sigma entries {outside}, but model {model!r} has {model_spec.state_dim} "
                "state entries: fix the cost's sigma_entries"
            )
        providers = {
            "model": self.get("model", model).provider.describe(),
            "env": self.get("env", env_spec.id).provider.describe(),
            "renderer": self.get("renderer", renderer.name).provider.describe(),
            "cost": self.get("cost", cost_spec.id).provider.describe(),
        }
        return Pairing(model_spec, renderer, env_spec, cost_spec, providers)

    def versions(self) -> dict[str, str]:
        """distribution → version of every plugin that contributed a component."""
        out = {}
        for table in self.components.values():
            for comp in table.values():
                out[comp.provider.distribution] = comp.provider.version
        return dict(sorted(out.items()))

    # ----------------------------------------------------------------------------------- registration
    def register(self, plugin: object, provider: Provider) -> None:
        """Register one plugin object and its components, hook by hook.

        A plugin pluggy refuses (a misspelt or mis-signed hook) raises :class:`PluginLoadError` and leaves the
        registry as it was. A hook that raises, or returns something that is not a list of valid specs of its
        kind, or a name twice, drops that hook's components only: the failure is appended to
        ``failures`` naming the hook, and the plugin's other hooks still register. A name another plugin
        already provides is kept as a collision (and a failure, unless ``prefer`` chooses): see :meth:`find`.
        """
        name = provider.plugin
        try:  # under its distribution too: two distributions may use one entry-point name (both then load)
            self.manager.register(plugin, name=f"{provider.distribution}:{name}")
        except (ValueError, pluggy.PluginValidationError) as exc:
            raise PluginLoadError(f"plugin {name!r}: {exc}") from exc
        try:
            self.manager.check_pending()
        except pluggy.PluginValidationError as exc:  # a misspelt hook: name the plugin, not its repr
            self.manager.unregister(plugin)
            raise PluginLoadError(f"plugin {name!r}: {exc}") from exc
        found: list[Component] = []
        for hook_name, kind in HOOK_KINDS.items():
            impl = getattr(plugin, hook_name, None)
            if impl is None:
                continue
            try:
                comps = self._collect(impl, hook_name, kind, provider, found)
            except Exception as exc:
                self.failures.append(LoadFailure(provider, _one_line(exc), traceback.format_exc(), hook=hook_name))
                continue
            found += comps
            clash = next((c for c in comps if c.key in self.components[kind] and c.key not in self.prefer), None)
            if clash is not None:  # both are kept, and a lookup of the name refuses until one is chosen
                first = self.components[kind][clash.key].provider.describe()
                error = f"hook {hook_name}: {kind} {clash.key!r} is already provided by {first}; set {PREFER_ENV_VAR}={clash.key}=DISTRIBUTION to choose"
                self.failures.append(LoadFailure(provider, error, "", hook=hook_name))
        for comp in found:
            self._file(comp)

    def _collect(
        self, impl: Any, hook_name: str, kind: str, provider: Provider, earlier: list[Component]
    ) -> list[Component]:
        """One hook's components, validated; PluginLoadError (naming the hook) if any of them is not valid."""
        expected = REGISTRY_TYPES[kind].__name__
        try:
            result = impl()
        except SpecError as exc:  # a spec built inside the hook refused its own fields
            raise PluginLoadError(f"hook {hook_name} built an invalid spec: {exc}") from exc
        except Exception as exc:
            raise PluginLoadError(f"hook {hook_name} raised {type(exc).__name__}: {exc}") from exc
        if not isinstance(result, (list, tuple)):
            raise PluginLoadError(f"hook {hook_name} must return a list of {expected}, got {type(result).__name__}")
        found: list[Component] = []
        for item in result:
            if not isinstance(item, REGISTRY_TYPES[kind]):
                raise PluginLoadError(
                    f"hook {hook_name} returned a {type(item).__name__}; expected lvspc_core.contracts.specs.{expected}"
                )
            key = key_of(item)
            clash = next((c for c in (*earlier, *found) if c.kind == kind and c.key == key), None)
            if clash is not None:  # one plugin registering a name twice is its own bug
                raise PluginLoadError(f"hook {hook_name}: {kind} {key!r} is already provided by {clash.provider.describe()}")
            found.append(Component(kind, item.name, _labelled(item, provider), provider))
        return found

    def _file(self, comp: Component) -> None:
        """File ``comp`` under its key; a key another plugin already has becomes a collision, never a silent
        replacement (nor a silent drop): looking it up then needs ``prefer`` to say which one is meant."""
        table = self.components[comp.kind]
        earlier = table.get(comp.key)
        if earlier is None:
            table[comp.key] = comp
            return
        self.collisions.setdefault((comp.kind, comp.key), [earlier]).append(comp)


def key_of(spec: Any) -> str:
    """What the registry files a spec under: an env's or a cost's versioned id (``tether-v1``,
    ``tether-v1/cartpole``), else its name."""
    return getattr(spec, "id", spec.name)


def _labelled(spec: Any, provider: Provider) -> Any:
    """The spec with each of its lazy factories told which plugin registered it (for the import error)."""
    label = f"{provider.plugin!r} from {provider.describe()}"
    lazy = {
        f.name: dataclasses.replace(value, plugin=label)
        for f in dataclasses.fields(spec)
        if isinstance(value := getattr(spec, f.name), LazyFactory)
    }
    return dataclasses.replace(spec, **lazy) if lazy else spec


def new_manager() -> pluggy.PluginManager:
    pm = pluggy.PluginManager(hookspecs.PROJECT_NAME)
    pm.add_hookspecs(hookspecs)
    return pm


def strict_from_env() -> bool:
    return os.environ.get(STRICT_ENV_VAR, "").strip().lower() in {"1", "true", "yes", "on"}


def prefer_from_env() -> dict[str, str]:
    """``$LVSPC_PREFER`` (``cartpole=lvspc-cartpole,tether-v1=lvspc-tether``) as name → distribution."""
    pairs = (item.partition("=") for item in os.environ.get(PREFER_ENV_VAR, "").split(",") if item.strip())
    return {name.strip(): dist.strip() for name, _, dist in pairs}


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
    registry = Registry(new_manager(), prefer=prefer_from_env())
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
        _raise_if_strict(registry, strict)
    for plugin, provider in extra:
        registry.register(plugin, provider)
        _raise_if_strict(registry, strict)
    return registry


def _raise_if_strict(registry: Registry, strict: bool) -> None:
    if strict and registry.failures:
        raise PluginLoadError(registry.failures[0].describe())


def _one_line(exc: BaseException) -> str:
    if isinstance(exc, (PluginLoadError, SpecError)):
        return str(exc)
    return f"{type(exc).__name__}: {exc}"
