"""The core's modules import each other without a loop and only down its layers (contracts ← method ←
bridges, testing ← harness ← diagnostics ← cli), the filter and the planner know nothing of learning, and the
plugins import the core only through its public API (``lvspc_core.PLUGIN_API``).

The graph is read from the source with ``ast`` (every ``import`` anywhere in a module: top level, inside
functions and under ``TYPE_CHECKING``), so a loop hidden in a function-level import counts too. Cycles are
found by the standard library's ``graphlib``.
"""

from __future__ import annotations

import ast
import graphlib
import pkgutil
from pathlib import Path

import pytest

import lvspc_core

PACKAGE = Path(lvspc_core.__file__).parent


def modules() -> dict[str, Path]:
    """Module name → source file of every module in lvspc_core (packages by their ``__init__.py``)."""
    found = {"lvspc_core": PACKAGE / "__init__.py"}
    for info in pkgutil.walk_packages([str(PACKAGE)], prefix="lvspc_core."):
        relative = Path(*info.name.split(".")[1:])
        found[info.name] = PACKAGE / relative / "__init__.py" if info.ispkg else PACKAGE / relative.with_suffix(".py")
    return found


def _owner(name: str, known: dict[str, Path]) -> str | None:
    """The lvspc_core module that ``name`` (a module, or a name inside one) lives in, or None."""
    while name and name not in known:
        name = name.rpartition(".")[0]
    return name or None


def imports_of(module: str, source: str, known: dict[str, Path]) -> set[str]:
    is_package = known[module].name == "__init__.py"
    package = module if is_package else module.rpartition(".")[0]
    out: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            out |= {_owner(alias.name, known) for alias in node.names} - {None}  # type: ignore[arg-type]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*parts, base] if base else parts)
            for alias in node.names:
                target = f"{base}.{alias.name}"
                owner = target if target in known else _owner(base, known)
                if owner is not None:
                    out.add(owner)
    out.discard(module)
    return out


def import_graph() -> dict[str, set[str]]:
    known = modules()
    return {name: imports_of(name, path.read_text(), known) for name, path in known.items()}


def first_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    try:
        tuple(graphlib.TopologicalSorter(graph).static_order())
    except graphlib.CycleError as exc:
        return list(exc.args[1])
    return None


def test_the_graph_is_read_from_the_source() -> None:
    graph = import_graph()
    assert "lvspc_core.contracts.specs" in graph["lvspc_core.control.mppi"]
    assert "lvspc_core.filtering.gpukf" in graph["lvspc_core.learning.gp"]
    assert {"lvspc_core.testing.registry", "lvspc_core.testing.subject"} <= graph["lvspc_core.testing.checks_env"]
    assert "lvspc_core.contracts.specs" in reachable(graph, "lvspc_core.learning.gp")  # through filtering.gpukf too


def test_the_core_has_no_import_cycle() -> None:
    assert first_cycle(import_graph()) is None


def test_a_cycle_is_found() -> None:
    """The finder is not blind: the loop the contract suite once had is reported."""
    graph = import_graph()
    graph["lvspc_core.testing.registry"] = graph["lvspc_core.testing.registry"] | {"lvspc_core.testing.suite"}
    cycle = first_cycle(graph)
    assert cycle is not None and "lvspc_core.testing.suite" in cycle and "lvspc_core.testing.registry" in cycle


def test_specs_is_the_bottom_floor() -> None:
    assert import_graph()["lvspc_core.contracts.specs"] == set()


def reachable(graph: dict[str, set[str]], start: str) -> set[str]:
    seen: set[str] = set()
    todo = [start]
    while todo:
        for dep in graph[todo.pop()] - seen:
            seen.add(dep)
            todo.append(dep)
    return seen


@pytest.mark.parametrize("package", ["lvspc_core.control", "lvspc_core.filtering"])
def test_control_and_filtering_do_not_reach_learning(package: str) -> None:
    """Not directly, and not through any module they import."""
    graph = import_graph()
    mine = [name for name in graph if name == package or name.startswith(package + ".")]
    assert len(mine) > 1, f"no modules under {package}"
    reached = {dep for name in mine for dep in reachable(graph, name) if dep.startswith("lvspc_core.learning")}
    assert reached == set()


def test_the_protocol_and_the_recorder_know_no_learner() -> None:
    """The protocol is plain rules; the recorder is handed values: neither reaches the algorithm or a baseline,
    and the recorder takes no run configuration (so LVSPC and the baselines share both)."""
    graph = import_graph()
    assert graph["lvspc_core.contracts.protocol"] == set()
    learners = {"lvspc_core.algorithm", "lvspc_core.harness.baseline", "lvspc_core.harness.runner"}
    assert reachable(graph, "lvspc_core.harness.recorder") & learners == set()
    assert "lvspc_core.config" not in graph["lvspc_core.harness.recorder"]


#: The core's layers, bottom first: a module imports only modules of its own layer or one below. ``lvspc_core``
#: itself (the package's face: hookimpl, PLUGIN_API) stands with the contracts.
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("contracts", ("lvspc_core", "lvspc_core.contracts")),
    (
        "method",
        (
            "lvspc_core.variants",
            "lvspc_core.trajectory",
            "lvspc_core.symbolic",
            "lvspc_core.config",
            "lvspc_core.devices",
            "lvspc_core.algorithm",
            "lvspc_core.switching",
            "lvspc_core.perception",
            "lvspc_core.filtering",
            "lvspc_core.control",
            "lvspc_core.learning",
        ),
    ),
    ("bridges and testing", ("lvspc_core.bridges", "lvspc_core.testing")),
    ("harness", ("lvspc_core.harness",)),
    ("diagnostics", ("lvspc_core.diagnostics",)),
    ("cli", ("lvspc_core.cli",)),
)


def layer_of(module: str) -> int:
    """The index in :data:`LAYERS` of the layer ``module`` belongs to (its longest matching prefix)."""
    matches = [
        (len(prefix), index)
        for index, (_, prefixes) in enumerate(LAYERS)
        for prefix in prefixes
        if module == prefix or module.startswith(prefix + ".")
    ]
    assert matches, f"{module} is on no layer: add it to LAYERS"
    return max(matches)[1]


def upward_imports(graph: dict[str, set[str]]) -> list[str]:
    return sorted(
        f"{module} ({LAYERS[layer_of(module)][0]}) imports {dep} ({LAYERS[layer_of(dep)][0]})"
        for module, deps in graph.items()
        for dep in deps
        if layer_of(dep) > layer_of(module)
    )


def test_every_module_is_on_a_layer() -> None:
    for module in import_graph():
        layer_of(module)


def test_the_layers_import_only_downwards() -> None:
    assert upward_imports(import_graph()) == []


def test_an_upward_import_is_found() -> None:
    """The rule is not blind: the method reaching the harness, or contracts reaching the method, is reported."""
    graph = import_graph()
    graph["lvspc_core.algorithm"] = graph["lvspc_core.algorithm"] | {"lvspc_core.harness.recorder"}
    graph["lvspc_core.contracts.specs"] = graph["lvspc_core.contracts.specs"] | {"lvspc_core.config"}
    assert upward_imports(graph) == [
        "lvspc_core.algorithm (method) imports lvspc_core.harness.recorder (harness)",
        "lvspc_core.contracts.specs (contracts) imports lvspc_core.config (method)",
    ]


# ------------------------------------------------------------------------------------ the plugins' side

PLUGINS = PACKAGE.parent / "plugins"


def core_imports(source: str) -> set[str]:
    """Every ``lvspc_core`` module a plugin file names in an import (``from lvspc_core.x import y`` names
    ``lvspc_core.x``; ``from lvspc_core import x`` names ``lvspc_core``; ``import lvspc_core.x.y``, the module
    itself)."""
    named: set[str] = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            named |= {alias.name for alias in node.names if alias.name.split(".")[0] == "lvspc_core"}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and (node.module or "").split(".")[0] == "lvspc_core":
            named.add(node.module or "")
    return named


def private_imports(files: dict[str, str]) -> list[str]:
    """``file: module`` for every core module outside :data:`lvspc_core.PLUGIN_API` that a plugin file imports."""
    return sorted(f"{name}: {module}" for name, source in files.items() for module in core_imports(source) - set(lvspc_core.PLUGIN_API))


def plugin_files() -> dict[str, str]:
    return {str(path.relative_to(PLUGINS)): path.read_text() for path in sorted(PLUGINS.rglob("*.py"))}


def test_plugins_import_the_core_through_its_public_api_only() -> None:
    files = plugin_files()
    assert len(files) > 50, f"plugin sources not found under {PLUGINS}"
    assert private_imports(files) == []


def test_a_private_import_is_found() -> None:
    """Each import form is read: a private module is reported, a public one is not."""
    files = {
        "a.py": "from lvspc_core.harness.runner import run\nfrom lvspc_core.contracts.specs import ImageSpec\n",
        "b.py": "def f():\n    import lvspc_core.perception.data as data\n",
        "c.py": "from lvspc_core import hookimpl\nfrom lvspc_core.testing import check_plugin\n",
    }
    assert private_imports(files) == ["a.py: lvspc_core.harness.runner", "b.py: lvspc_core.perception.data"]


def test_the_public_api_names_real_modules() -> None:
    known = modules()
    assert [name for name in lvspc_core.PLUGIN_API if name not in known] == []


def run_config_readers() -> list[str]:
    """The modules of the method (bar config.py itself) that import ``RunConfig``."""
    readers = []
    for name, path in modules().items():
        if name == "lvspc_core.config" or layer_of(name) != 1:
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "lvspc_core.config":
                if any(alias.name == "RunConfig" for alias in node.names):
                    readers.append(name)
    return sorted(set(readers))


def test_the_method_takes_its_sections_not_the_run_configuration() -> None:
    """Each stage receives the configuration sections it reads (the controller its Settings, perception a
    PerceptionSource); only the harness, which assembles them, sees the whole RunConfig."""
    assert run_config_readers() == []
