"""Run settings as documents: the reference page docs/settings.md, and a resolved configuration as TOML.

Each setting's meaning and unit is written once, in its ``Field(description=...)`` in :mod:`lvspc_core.config`;
the page is generated from those models and :data:`~lvspc_core.config.PRESETS`, so it cannot drift from the
code (``tests/test_settings_doc.py`` regenerates it and compares). ``lvspc config --markdown`` prints it and
``lvspc config --show`` prints a resolved configuration in the TOML form ``--config FILE`` reads back.
"""

from __future__ import annotations

import json
import math
import types
import typing
from typing import Any

import annotated_types
from pydantic import BaseModel
from pydantic.fields import FieldInfo

from lvspc_core.config import PRESETS, RunConfig, config_to_dict

#: The one command that rewrites docs/settings.md from the code.
REGENERATE = "./dev lvspc config --markdown > docs/settings.md"

_BOUNDS = ((annotated_types.Ge, "≥"), (annotated_types.Gt, ">"), (annotated_types.Le, "≤"), (annotated_types.Lt, "<"))

_INTRO = f"""# Run settings

Every setting of `lvspc run` (and `collect`, `train`, `sweep`'s `[run]` table), its default, its unit, what it
does, and what each preset changes. Values resolve in this order, later winning: the preset (`--preset`,
default `quick`) → a TOML file (`--config FILE`) → the options `--model`, `--env`, ... → `--set key=value`
(dotted keys, JSON values: `--set mppi.noise_std=0.3`). In a TOML file a section's settings go under its table
(`[mppi]` then `noise_std = 0.3`). See what a combination resolves to, in the TOML `--config` reads:

```bash
lvspc config --show --preset smoke --set mppi.samples=100     # --json for JSON
```

A value outside its range, an unknown key or a wrong type is refused in one line naming the setting. A
run stores its resolved settings in `config.json`.

Units: σʸ and everything compared with it are in the units of the labels `y = z[:m]` (the simple model's
world units, e.g. metres), not normalised; MPPI's exploration noise is relative to each control's range. This
page is generated from `lvspc_core/config.py`; regenerate it with `{REGENERATE}`.
"""


def _type_name(annotation: Any) -> str:
    """A field's annotation in the words a TOML author needs (``int``, ``float or None``, one of …)."""
    origin = typing.get_origin(annotation)
    if origin is typing.Annotated:
        return _type_name(typing.get_args(annotation)[0])
    if origin is typing.Literal:
        return " | ".join(f"`{json.dumps(choice)}`" for choice in typing.get_args(annotation))
    if origin in (typing.Union, types.UnionType):
        return " or ".join("None" if a is type(None) else _type_name(a) for a in typing.get_args(annotation))
    if origin is tuple:
        args = typing.get_args(annotation)
        if len(args) == 2 and args[1] is Ellipsis:
            return f"list of {_type_name(args[0])}"
        return f"list of {len(args)} {_type_name(args[0])}"
    return getattr(annotation, "__name__", str(annotation))


def _bounds(info: FieldInfo) -> str:
    return ", ".join(f"{sign} {getattr(m, type(m).__name__.lower())}" for m in info.metadata for cls, sign in _BOUNDS if isinstance(m, cls))


def _value(value: Any) -> str:
    return "None" if value is None else json.dumps(value, ensure_ascii=False)


def _preset_value(preset: dict[str, Any], path: tuple[str, ...]) -> tuple[bool, Any]:
    node: Any = preset
    for part in path:
        if not isinstance(node, dict) or part not in node:
            return False, None
        node = node[part]
    return True, list(node) if isinstance(node, tuple) else node


def _rows(model: type[BaseModel], prefix: tuple[str, ...], defaults: dict[str, Any]) -> list[str]:
    rows = []
    for name, info in model.model_fields.items():
        if isinstance(info.annotation, type) and issubclass(info.annotation, BaseModel):
            continue
        path = (*prefix, name)
        changes = []
        for preset, values in PRESETS.items():
            given, value = _preset_value(values, path)
            if given and value != defaults[name]:
                changes.append(f"{preset}: `{_value(value)}`")
        kind = _type_name(info.annotation) + (f", {_bounds(info)}" if _bounds(info) else "")
        cells = [f"`{'.'.join(path)}`", kind, f"`{_value(defaults[name])}`", "; ".join(changes), info.description or ""]
        rows.append("| " + " | ".join(cell.replace("|", "\\|") for cell in cells) + " |")  # a pipe would end a cell
    return rows


def _table(model: type[BaseModel], prefix: tuple[str, ...], defaults: dict[str, Any]) -> str:
    head = ["| setting | type | default | presets that change it | what it does |", "|---|---|---|---|---|"]
    return "\n".join(head + _rows(model, prefix, defaults))


def settings_markdown() -> str:
    """docs/settings.md: one table for the run's own settings, then one per section, in RunConfig's order."""
    defaults = RunConfig().model_dump(mode="json")
    parts = [_INTRO, "## The run", "", _table(RunConfig, (), defaults), ""]
    for name, info in RunConfig.model_fields.items():
        section = info.annotation
        if isinstance(section, type) and issubclass(section, BaseModel):
            doc = " ".join((section.__doc__ or "").split())
            parts += [f"## `[{name}]`", "", doc, "", _table(section, (name,), defaults[name]), ""]
    return "\n".join(parts)


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)  # a JSON string is a TOML basic string
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {type(value).__name__} {value!r}")


def _toml_lines(values: dict[str, Any]) -> list[str]:
    """``key = value`` per scalar; TOML has no null, so an unset (None) setting is a comment, and stays unset."""
    return [f"# {k} is unset (None)" if v is None else f"{k} = {_toml_value(v)}" for k, v in values.items() if not isinstance(v, dict)]


def config_toml(config: RunConfig) -> str:
    """The resolved configuration as a TOML file that ``--config`` reads back to the same configuration."""
    data = config_to_dict(config)
    lines = _toml_lines(data)
    for name, values in data.items():
        if isinstance(values, dict):
            lines += ["", f"[{name}]", *_toml_lines(values)]
    return "\n".join(lines) + "\n"
