"""The core's modules import each other without a loop, and the filter and the planner know nothing of learning.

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
    assert "lvspc_core.specs" in graph["lvspc_core.control.mppi"]
    assert "lvspc_core.filtering.gpukf" in graph["lvspc_core.learning.gp"]
    assert {"lvspc_core.testing.registry", "lvspc_core.testing.subject"} <= graph["lvspc_core.testing.checks_env"]
    assert "lvspc_core.specs" in reachable(graph, "lvspc_core.learning.gp")  # through filtering.gpukf too


def test_the_core_has_no_import_cycle() -> None:
    assert first_cycle(import_graph()) is None


def test_a_cycle_is_found() -> None:
    """The finder is not blind: the loop the contract suite once had is reported."""
    graph = import_graph()
    graph["lvspc_core.testing.registry"] = graph["lvspc_core.testing.registry"] | {"lvspc_core.testing.suite"}
    cycle = first_cycle(graph)
    assert cycle is not None and "lvspc_core.testing.suite" in cycle and "lvspc_core.testing.registry" in cycle


def test_specs_is_the_bottom_floor() -> None:
    assert import_graph()["lvspc_core.specs"] == set()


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
    assert graph["lvspc_core.protocol"] == set()
    learners = {"lvspc_core.algorithm", "lvspc_core.baseline", "lvspc_core.runner"}
    assert reachable(graph, "lvspc_core.recorder") & learners == set()
    assert "lvspc_core.config" not in graph["lvspc_core.recorder"]
