"""docs/hooks.md documents every hookspec with its exact signature, and nothing that is not a hook.

After datasette's ``test_plugin_hooks_are_documented``: the reference cannot silently fall behind the code.
"""

from __future__ import annotations

import inspect
import re
from pathlib import Path

import pytest

from lvspc_core.contracts import hookspecs

DOC = Path(__file__).resolve().parents[1] / "docs" / "hooks.md"
SECTION = re.compile(r"^## `(?P<name>lvspc_\w+)`\s*$(?P<body>.*?)(?=^## |\Z)", re.M | re.S)
SIGNATURE = re.compile(r"```python\s*\n(?P<sig>def .*?)\n```", re.S)


def hookspec_functions() -> dict[str, object]:
    marker = f"{hookspecs.PROJECT_NAME}_spec"
    return {name: f for name, f in vars(hookspecs).items() if callable(f) and hasattr(f, marker)}


def signature_text(name: str, function: object) -> str:
    """``def name(a: T, ...) -> R`` with annotations as written (the module uses postponed annotations)."""
    sig = inspect.signature(function)  # type: ignore[arg-type]

    def ann(value: object) -> str:
        return value if isinstance(value, str) else inspect.formatannotation(value)

    params = ", ".join(
        p.name + (f": {ann(p.annotation)}" if p.annotation is not inspect.Parameter.empty else "")
        for p in sig.parameters.values()
    )
    returns = "" if sig.return_annotation is inspect.Signature.empty else f" -> {ann(sig.return_annotation)}"
    return f"def {name}({params}){returns}"


def documented() -> dict[str, str]:
    sections = {m["name"]: m["body"] for m in SECTION.finditer(DOC.read_text())}
    out = {}
    for name, body in sections.items():
        match = SIGNATURE.search(body)
        out[name] = " ".join(match["sig"].split()) if match else ""
    return out


def test_there_are_hookspecs_to_document() -> None:
    assert set(hookspec_functions()) >= {"lvspc_register_models", "lvspc_register_envs"}


@pytest.mark.parametrize("name", sorted(hookspec_functions()))
def test_hook_is_documented_with_its_exact_signature(name: str) -> None:
    docs = documented()
    assert name in docs, f"docs/hooks.md has no '## `{name}`' section"
    assert docs[name] == signature_text(name, hookspec_functions()[name])


def test_docs_describe_no_hook_that_does_not_exist() -> None:
    assert set(documented()) - set(hookspec_functions()) == set()


def test_the_signature_check_can_fail() -> None:
    """A hook with one more argument is not matched by its old documentation."""

    def lvspc_register_models(registry: Registry) -> list[SimpleModel]:  # noqa: F821 (postponed annotations)
        raise AssertionError("never called")

    assert signature_text("lvspc_register_models", lvspc_register_models) != documented()["lvspc_register_models"]
    assert signature_text("lvspc_register_models", lvspc_register_models) == (
        "def lvspc_register_models(registry: Registry) -> list[SimpleModel]"
    )


GUIDE = DOC.parent / "plugin-guide.md"


def test_plugin_guide_lists_every_contract_check_under_its_kind() -> None:
    from lvspc_core.testing import checks_for

    rows = re.findall(r"^\| (\w+) \| `(check_\w+)` \|", GUIDE.read_text(), re.M)
    expected = [(kind, c.__name__) for kind in ("model", "renderer", "env", "cost") for c in checks_for(kind)]
    assert rows == expected
