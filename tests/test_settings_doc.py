"""docs/settings.md is generated from the configuration models and is current; ``lvspc config`` prints what a
combination of preset, file and ``--set`` resolves to, in a form ``--config`` reads back unchanged."""

from __future__ import annotations

import json
import tomllib
from pathlib import Path

import pytest
from pydantic import BaseModel

from lvspc_core.cli import main
from lvspc_core.config import PRESETS, RunConfig, config_to_dict, resolve_config
from lvspc_core.harness.settings_doc import REGENERATE, config_toml, settings_markdown

DOC = Path(__file__).resolve().parents[1] / "docs" / "settings.md"


def every_field() -> list[tuple[str, object]]:
    """(dotted name, FieldInfo) of every setting, sections' fields included."""
    out = []
    for name, info in RunConfig.model_fields.items():
        section = info.annotation
        if isinstance(section, type) and issubclass(section, BaseModel):
            out += [(f"{name}.{sub}", sub_info) for sub, sub_info in section.model_fields.items()]
        else:
            out.append((name, info))
    return out


def row(page: str, setting: str) -> list[str]:
    [line] = [line for line in page.splitlines() if line.startswith(f"| `{setting}` |")]
    return [cell.strip() for cell in line.strip("|").split(" | ")]


def test_the_committed_page_is_the_generated_one() -> None:
    assert DOC.read_text() == settings_markdown(), f"docs/settings.md is out of date; regenerate with: {REGENERATE}"


@pytest.mark.parametrize("setting", [name for name, _ in every_field()])
def test_every_setting_is_described_on_the_page(setting: str) -> None:
    info = dict(every_field())[setting]
    assert info.description, f"{setting} has no Field(description=...) in lvspc_core/config.py"
    cells = row(settings_markdown(), setting)
    assert len(cells) == 5 and cells[4] == info.description.replace("|", "\\|")


def test_rows_give_type_bounds_default_and_each_presets_change() -> None:
    page = settings_markdown()
    assert row(page, "perception.trajectories")[1:4] == ["int, ≥ 1", "`5000`", "quick: `1500`; smoke: `40`"]
    assert row(page, "mppi.noise_std")[1:4] == ["float, > 0", "`0.5`", ""]  # no preset changes it
    assert row(page, "mppi.samples")[3] == "smoke: `64`"  # quick sets 1000, the default: not a change
    assert row(page, "perception.conv_channels")[3] == "quick: `[16, 32, 32, 64]`; smoke: `[4, 8, 8, 8]`"
    assert row(page, "eval_tasks")[1:3] == ["int or None, ≥ 1", "`None`"]
    assert row(page, "gp.objective")[1] == '`"elbo"` \\| `"marginal"`'
    assert "relative" in row(page, "mppi.noise_std")[4] and "absolute" in row(page, "sysid.uncertainty_threshold")[4]
    documented = {line.split("`")[1] for line in page.splitlines() if line.startswith("| `")}
    assert documented == {name for name, _ in every_field()}


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_the_toml_form_reads_back_to_the_same_configuration(preset: str, tmp_path: Path) -> None:
    config = resolve_config(preset=preset, overrides={"mppi.noise_std": 0.25, "record_episodes": [1], "cache_dir": 'a "quoted" dir'})
    path = tmp_path / "config.toml"
    path.write_text(config_toml(config))
    assert tomllib.loads(path.read_text())["mppi"]["noise_std"] == 0.25
    assert resolve_config(file=path) == config


def test_config_show_prints_the_resolved_configuration(capsys, tmp_path: Path) -> None:
    assert main(["config", "--show", "--preset", "smoke", "--set", "mppi.samples=100"]) == 0
    shown = capsys.readouterr().out
    expected = resolve_config(preset="smoke", overrides={"mppi.samples": 100})
    assert tomllib.loads(shown)["mppi"]["samples"] == 100
    (tmp_path / "shown.toml").write_text(shown)
    assert resolve_config(file=tmp_path / "shown.toml") == expected
    assert main(["config", "--json", "--preset", "smoke", "--set", "mppi.samples=100"]) == 0
    assert json.loads(capsys.readouterr().out) == config_to_dict(expected)


def test_config_markdown_prints_the_page_and_refuses_resolution_options(capsys) -> None:
    assert main(["config", "--markdown"]) == 0
    assert capsys.readouterr().out == settings_markdown()
    assert main(["config", "--markdown", "--preset", "smoke"]) == 2
    assert "drop --json, --preset" in capsys.readouterr().err


def test_config_with_a_bad_value_is_one_line_naming_it(capsys) -> None:
    assert main(["config", "--set", "mppi.noise_std=-1"]) == 2
    err = capsys.readouterr().err
    assert "mppi.noise_std" in err and len(err.strip().splitlines()) == 1
