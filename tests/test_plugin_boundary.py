"""Plugins meet only at their public names: a plugin imports another only as a declared dependency, only
through what that plugin publishes, and no plugin's own modules import each other in a loop.

Read from the source with ``ast`` (every ``import`` in every file under ``plugins/``: top level, inside
functions, in tests), so a reach hidden in a function-level import counts too. What a plugin publishes is the
``__all__`` of its package's ``__init__.py``: names there may be imported from the package, and a name there
that is a submodule makes that module public (its own ``__all__``, or else its names without a leading
underscore). Dependencies are the ``[project] dependencies`` of the importing plugin's ``pyproject.toml``.
"""

from __future__ import annotations

import ast
import graphlib
import re
import tomllib
from dataclasses import dataclass
from pathlib import Path

import pytest

PLUGINS = Path(__file__).resolve().parents[1] / "plugins"


def canonical(distribution: str) -> str:
    """A distribution name as packaging compares them (PEP 503): lower case, runs of ``-_.`` as one ``-``."""
    return re.sub(r"[-_.]+", "-", distribution).lower()


def requirement_name(requirement: str) -> str:
    """The distribution a requirement string names (``"lvspc-cartpole>=0.4,<0.5"`` → ``lvspc-cartpole``)."""
    match = re.match(r"\s*([A-Za-z0-9][A-Za-z0-9._-]*)", requirement)
    if match is None:
        raise ValueError(f"cannot read a distribution name from the requirement {requirement!r}")
    return canonical(match.group(1))


def literal_all(source: str) -> tuple[str, ...] | None:
    """The strings of a module's top-level ``__all__ = [...]`` (or tuple), or None where it has none."""
    for node in ast.parse(source).body:
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "__all__" for t in node.targets):
            return tuple(ast.literal_eval(node.value))
    return None


@dataclass(frozen=True)
class Plugin:
    """One folder under ``plugins/``: its distribution, its package, what it depends on and what it publishes."""

    folder: Path
    distribution: str
    package: str
    dependencies: frozenset[str]
    public: frozenset[str]

    def is_module(self, name: str) -> bool:
        """Whether ``name`` is a submodule of the package."""
        root = self.folder / self.package
        return (root / f"{name}.py").is_file() or (root / name / "__init__.py").is_file()

    def module_public(self, module: str) -> frozenset[str] | None:
        """The public names of the published submodule ``module`` (None: every name without a leading ``_``)."""
        path = self.folder / self.package / f"{module}.py"
        names = literal_all(path.read_text()) if path.is_file() else None
        return frozenset(names) if names is not None else None


def read_plugin(folder: Path) -> Plugin:
    project = tomllib.loads((folder / "pyproject.toml").read_text())["project"]
    packages = sorted(p.parent.name for p in folder.glob("*/__init__.py") if p.parent.name != "tests")
    if len(packages) != 1:
        raise ValueError(f"{folder.name}: expected one package folder beside pyproject.toml, found {packages}")
    init = (folder / packages[0] / "__init__.py").read_text()
    return Plugin(
        folder=folder,
        distribution=canonical(project["name"]),
        package=packages[0],
        dependencies=frozenset(requirement_name(r) for r in project.get("dependencies", [])),
        public=frozenset(literal_all(init) or ()),
    )


def installed_plugins() -> dict[str, Plugin]:
    """Package name → plugin, for every folder under ``plugins/`` with a ``pyproject.toml``."""
    plugins = [read_plugin(p.parent) for p in sorted(PLUGINS.glob("*/pyproject.toml"))]
    return {p.package: p for p in plugins}


def _imports(tree: ast.AST) -> list[tuple[int, str, tuple[str, ...]]]:
    """(line, module, names) of every absolute import; ``import a.b`` gives names ``()``."""
    found: list[tuple[int, str, tuple[str, ...]]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name, ()) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module, tuple(alias.name for alias in node.names)))
    return found


def boundary_violations(importer: Plugin, source: str, where: str, plugins: dict[str, Plugin]) -> list[str]:
    """Every import in ``source`` (a file of ``importer``) of another plugin that is undeclared or private."""
    out = []
    for line, module, names in _imports(ast.parse(source)):
        top, *rest = module.split(".")
        other = plugins.get(top)
        if other is None or other.package == importer.package:
            continue
        at = f"{where}:{line}: {importer.distribution} imports {module}"
        if other.distribution not in importer.dependencies:
            out.append(
                f"{at}, but {other.distribution} is not a dependency of {importer.distribution}: "
                f"add it to [project] dependencies in {importer.folder.name}/pyproject.toml"
            )
        hint = f"import it from {other.package}'s __all__ ({', '.join(sorted(other.public)) or 'empty'}) instead"
        private = [part for part in rest + list(names) if part.startswith("_")]
        if private:
            out.append(f"{at}: {', '.join(private)} is private to {other.distribution}; {hint}")
            continue
        if len(rest) > 1 or (rest and not (rest[0] in other.public and other.is_module(rest[0]))):
            out.append(f"{at}: {module} is not a module {other.distribution} publishes; {hint}")
            continue
        if not rest:
            unlisted = [n for n in names if n not in other.public]
        else:
            public = other.module_public(rest[0])
            unlisted = [n for n in names if public is not None and n not in public]
        if unlisted:
            out.append(f"{at}: {', '.join(unlisted)} not in the public names of {module}; {hint}")
    return out


def plugin_files(plugin: Plugin) -> list[Path]:
    return sorted(p for p in plugin.folder.rglob("*.py") if not any(part.endswith(".egg-info") for part in p.parts))


PLUGIN_LIST = sorted(installed_plugins().values(), key=lambda p: p.package)


@pytest.mark.parametrize("plugin", PLUGIN_LIST, ids=lambda p: p.folder.name)
def test_a_plugin_imports_others_only_as_declared_dependencies_through_public_names(plugin: Plugin) -> None:
    plugins = installed_plugins()
    violations = []
    for path in plugin_files(plugin):
        where = path.relative_to(PLUGINS.parent).as_posix()
        violations += boundary_violations(plugin, path.read_text(), where, plugins)
    assert not violations, "\n".join(violations)


@pytest.mark.parametrize("plugin", PLUGIN_LIST, ids=lambda p: p.folder.name)
def test_a_plugins_own_modules_import_each_other_without_a_loop(plugin: Plugin) -> None:
    """Function-level imports included: a loop hidden inside a function is still a loop."""
    package = plugin.folder / plugin.package
    names = {
        ".".join((plugin.package, *p.relative_to(package).with_suffix("").parts)).removesuffix(".__init__"): p
        for p in package.rglob("*.py")
    }
    graph: dict[str, set[str]] = {}
    for name, path in names.items():
        targets = set()
        for _, module, imported in _imports(ast.parse(path.read_text())):
            targets |= {t for t in (module, *(f"{module}.{n}" for n in imported)) if t in names}
        graph[name] = targets - {name, plugin.package}  # importing a submodule runs the package first, never a loop
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        pytest.fail(f"{plugin.distribution}: import loop {' -> '.join(exc.args[1])}")


def test_every_camera_name_is_written_in_one_place_at_most() -> None:
    """An env and a renderer pair on their camera name: spelt out in two plugins, the pair can drift apart.

    Every camera the installed envs and renderers register is looked for as a string literal in the plugins'
    package sources; a name built at run time (``f"rope/overhead{resolution}"``) appears in none, which is
    fine: what counts is that no second plugin writes it again.
    """
    from lvspc_core.contracts.registry import load_plugins

    registry = load_plugins(strict=False)
    cameras = {c.spec.camera for kind in ("env", "renderer") for c in registry.components[kind].values()}
    assert "tether/front" in cameras  # the scan below sees the registered plugins
    sources = {
        path: {n.value for n in ast.walk(ast.parse(path.read_text())) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
        for plugin in PLUGIN_LIST
        for path in plugin_files(plugin)
        if "tests" not in path.relative_to(plugin.folder).parts
    }
    written = {camera: sorted(str(p.relative_to(PLUGINS)) for p, strings in sources.items() if camera in strings) for camera in cameras}
    assert not {c: files for c, files in written.items() if len(files) > 1}, written


@pytest.mark.parametrize("plugin", PLUGIN_LIST, ids=lambda p: p.folder.name)
def test_every_published_name_exists(plugin: Plugin) -> None:
    module = __import__(plugin.package)
    missing = sorted(n for n in plugin.public if not hasattr(module, n))
    assert not missing, f"{plugin.package}.__all__ names {missing}, which {plugin.package} does not define"


# ---------------------------------------------------------------------------------- the rule on known cases


def _toy(folder: str, package: str, dependencies: tuple[str, ...], public: tuple[str, ...]) -> Plugin:
    return Plugin(PLUGINS / folder, package.replace("_", "-"), package, frozenset(dependencies), frozenset(public))


TOYS = {
    "lvspc_model": _toy("model", "lvspc_model", (), ("MODEL", "camera")),
    "lvspc_env": _toy("env", "lvspc_env", ("lvspc-model",), ()),
    "lvspc_other": _toy("other", "lvspc_other", (), ("THING",)),
}


@pytest.mark.parametrize(
    ("source", "expected"),
    [
        ("from lvspc_model import MODEL", None),
        ("import lvspc_model", None),
        ("from lvspc_model import camera", None),
        ("from lvspc_other import THING", "not a dependency"),
        ("from lvspc_model import dynamics", "not in the public names"),
        ("from lvspc_model import _secret", "private"),
        ("from lvspc_model._impl import MODEL", "private"),
        ("def f():\n    from lvspc_model.renderer import Renderer", "not a module"),
        ("import lvspc_model.renderer", "not a module"),
        ("from lvspc_model.camera.deep import x", "not a module"),
    ],
)
def test_the_rule_on_known_imports(source: str, expected: str | None, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(Plugin, "is_module", lambda self, name: name == "camera")
    monkeypatch.setattr(Plugin, "module_public", lambda self, module: None)
    found = boundary_violations(TOYS["lvspc_env"], source, "env/x.py", TOYS)
    if expected is None:
        assert found == []
    else:
        assert len(found) == 1 and expected in found[0], found


def test_the_dependency_is_read_from_the_requirement() -> None:
    assert [requirement_name(r) for r in ("lvspc-cartpole>=0.4,<0.5", "lvspc_rigid.link", "torch >=2.2")] == [
        "lvspc-cartpole",
        "lvspc-rigid-link",
        "torch",
    ]
