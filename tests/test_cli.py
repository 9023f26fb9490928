"""The ``lvspc`` command: help everywhere, plugin listing and its failures, ``check`` verdicts, config errors.

Plugins are fake installed distributions on ``sys.path`` (the ``fake_dist`` fixture), so ``lvspc`` discovers
them exactly as pip-installed ones; the repository's own plugins are installed too and are ignored here.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from lvspc_core.cli import build_parser, main, parse_overrides

COMMANDS = ("plugins", "check", "collect", "train", "run", "baseline", "sweep", "report", "diagnose", "config", "cache", "select")

GOOD = """
from lvspc_core.testing.toys import ToyPlugin
plugin = ToyPlugin()
"""

BROKEN_IMPORT = """
import simulator_that_does_not_exist
"""

BROKEN_ENV = """
import dataclasses
from lvspc_core import hookimpl
from lvspc_core.testing.toys import ToyTrackEnv, toy_env_spec


class CloseOnce(ToyTrackEnv):
    def close(self):
        if self._closed:
            raise RuntimeError("already closed")
        super().close()


@hookimpl
def lvspc_register_envs():
    return [dataclasses.replace(toy_env_spec(), name="fragile", factory=CloseOnce)]
"""


@pytest.fixture
def plugins(fake_dist) -> None:
    fake_dist("lvspc-toy", "1.0.0", {"toy": "cli_good_plugin:plugin"}, {"cli_good_plugin": GOOD})
    fake_dist("lvspc-broken", "0.2.0", {"broken": "cli_broken_plugin"}, {"cli_broken_plugin": BROKEN_IMPORT})
    fake_dist("lvspc-fragile", "0.3.0", {"fragile": "cli_fragile_plugin"}, {"cli_fragile_plugin": BROKEN_ENV})


def test_help_everywhere(capsys) -> None:
    with pytest.raises(SystemExit) as top:
        main(["--help"])
    assert top.value.code == 0
    text = capsys.readouterr().out
    assert all(cmd in text for cmd in COMMANDS)
    for cmd in COMMANDS:
        with pytest.raises(SystemExit) as sub:
            main([cmd, "--help"])
        assert sub.value.code == 0
        assert f"usage: lvspc {cmd}" in capsys.readouterr().out


def test_run_options_are_shared_by_the_pipeline_commands() -> None:
    parser = build_parser()
    for cmd in ("collect", "train", "run"):
        args = parser.parse_args([cmd, "--model", "m", "--env", "e", "--preset", "smoke", "--episodes", "3", "--seed", "4",
                                  "--device", "cpu", "--dtype", "float64", "--set", "mppi.samples=8", "--out", "o"])
        assert (args.model, args.env, args.preset, args.episodes, args.seed, args.device, args.dtype, args.out) == (
            "m", "e", "smoke", 3, 4, "cpu", "float64", "o"
        )
        assert args.set == ["mppi.samples=8"]


def test_set_values_parse_as_json_when_they_can() -> None:
    assert parse_overrides(["mppi.samples=100", "variant=no-gp", "filter.sample_observation=false", "x=[1, 2]", "s=1e-3"]) == {
        "mppi.samples": 100, "variant": "no-gp", "filter.sample_observation": False, "x": [1, 2], "s": 1e-3,
    }


def test_bad_configuration_is_a_usage_error_naming_the_field(capsys) -> None:
    assert main(["collect", "--preset", "smoke", "--set", "mppi.samples=0"]) == 2
    err = capsys.readouterr().err
    assert "mppi.samples" in err and "0" in err
    assert main(["run", "--set", "mppi.samples"]) == 2
    assert "key=value" in capsys.readouterr().err


def test_plugins_json_lists_components_and_failures(plugins, capsys) -> None:
    assert main(["plugins", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)
    mine = {(c["name"], c["kind"], c["distribution"], c["version"]) for c in listing["components"] if c["distribution"] == "lvspc-toy"}
    assert mine == {
        ("toy_integrator", "model", "lvspc-toy", "1.0.0"),
        ("toy_dot", "renderer", "lvspc-toy", "1.0.0"),
        ("toy_track", "env", "lvspc-toy", "1.0.0"),
        ("toy_track-v0/toy_integrator", "cost", "lvspc-toy", "1.0.0"),
    }
    [failure] = [f for f in listing["failures"] if f["plugin"] == "broken"]
    assert failure["distribution"] == "lvspc-broken" and failure["version"] == "0.2.0"
    assert failure["entry_point"] == "broken = cli_broken_plugin"
    assert "ModuleNotFoundError" in failure["error"] and "simulator_that_does_not_exist" in failure["error"]
    assert set(failure) == {"plugin", "distribution", "version", "entry_point", "error"}


def test_plugins_table_and_strict_mode(plugins, capsys, monkeypatch) -> None:
    assert main(["plugins"]) == 0
    table = capsys.readouterr().out
    assert table.splitlines()[0].split() == ["NAME", "KIND", "DISTRIBUTION", "VERSION"]
    assert any(line.split() == ["toy_dot", "renderer", "lvspc-toy", "1.0.0"] for line in table.splitlines())
    assert "failed to load" in table and "lvspc-broken 0.2.0" in table
    assert main(["plugins", "--strict"]) == 1
    monkeypatch.setenv("LVSPC_STRICT_PLUGINS", "1")
    assert main(["plugins", "--json"]) == 1
    capsys.readouterr()


#: A second pairing beside the toy plugin's: its own model, renderer, two versions of its env, and its cost.
TWIN = """
import dataclasses
from lvspc_core import hookimpl
from lvspc_core.testing.toys import toy_cost_spec, toy_env_spec, toy_model, toy_renderer_spec


@hookimpl
def lvspc_register_models():
    return [dataclasses.replace(toy_model(), name="twin_model")]


@hookimpl
def lvspc_register_renderers():
    return [dataclasses.replace(toy_renderer_spec(), name="twin_dot", model="twin_model")]


@hookimpl
def lvspc_register_envs():
    return [dataclasses.replace(toy_env_spec(), name="twin_env", version=v) for v in (1, 2)]


@hookimpl
def lvspc_register_costs():
    return [dataclasses.replace(toy_cost_spec(), env="twin_env", env_version=2, model="twin_model", name="twin_model")]
"""


@pytest.fixture
def twin(plugins, fake_dist) -> None:
    fake_dist("lvspc-twin", "0.4.0", {"twin": "cli_twin_plugin"}, {"cli_twin_plugin": TWIN})


def test_plugins_list_each_version_of_an_env_once_with_its_version(twin, capsys) -> None:
    assert main(["plugins"]) == 0
    rows = [cells for line in capsys.readouterr().out.splitlines() if (cells := line.split())[:1] and "lvspc-twin" in cells and cells[1] == "env"]
    assert rows == [["twin_env-v1", "env", "lvspc-twin", "0.4.0"], ["twin_env-v2", "env", "lvspc-twin", "0.4.0"]]
    assert main(["plugins", "--json"]) == 0
    listing = json.loads(capsys.readouterr().out)["components"]
    envs = [(c["name"], c["id"], c["env_version"]) for c in listing if c["distribution"] == "lvspc-twin" and c["kind"] == "env"]
    assert envs == [("twin_env", "twin_env-v1", 1), ("twin_env", "twin_env-v2", 2)]
    [model] = [c for c in listing if c["name"] == "twin_model"]
    assert (model["id"], model["env_version"]) == ("twin_model", None)


def test_check_of_two_pairings_pairs_only_components_with_a_cost(twin, capsys) -> None:
    assert main(["check", "toy_integrator", "toy_track", "twin_model", "twin_env-v2"]) == 0
    lines = capsys.readouterr().out.splitlines()
    pairings = sorted(line for line in lines if "check_pairing" in line)
    assert pairings == [
        "PASS  toy_track_toy_integrator-check_pairing: renderer toy_dot, cost toy_track-v0/toy_integrator",
        "PASS  twin_env_twin_model-check_pairing: renderer twin_dot, cost twin_env-v2/twin_model",
    ]
    assert not any(line.startswith("FAIL") for line in lines)


def test_check_of_a_model_and_env_without_a_cost_reports_the_missing_cost(twin, capsys) -> None:
    assert main(["check", "twin_model", "toy_track", "-k", "check_pairing"]) == 1
    out = capsys.readouterr().out
    assert "FAIL  toy_track_twin_model-check_pairing" in out and "toy_track/twin_model" in out


def test_check_passes_a_good_model_and_env_with_their_pairing(plugins, capsys) -> None:
    assert main(["check", "toy_integrator", "toy_track"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "PASS  toy_integrator-check_dynamics_finite" in lines
    assert "PASS  toy_track-check_env_seeded_determinism" in lines
    assert "PASS  toy_track-check_env_has_renderer: renderers: toy_dot" in lines
    assert "PASS  toy_track_toy_integrator-check_pairing: renderer toy_dot, cost toy_track-v0/toy_integrator" in lines
    assert "PASS  toy_dot-check_renderer_states_differ" in lines  # the pair's renderer and cost are checked too
    assert "PASS  toy_track_toy_integrator-check_cost_reached" in lines
    assert not any(line.startswith("FAIL") for line in lines)


def test_check_fails_naming_the_check_for_a_broken_component(plugins, capsys) -> None:
    assert main(["check", "fragile"]) == 1
    out = capsys.readouterr().out
    assert "FAIL  fragile-check_env_close_twice: raised RuntimeError: already closed" in out
    assert "PASS  fragile-check_env_api" in out
    assert out.strip().splitlines()[-1] == "failed: fragile-check_env_close_twice"
    assert main(["check", "fragile", "--xfail", "check_env_close_twice=known"]) == 0
    assert "XFAIL fragile-check_env_close_twice" in capsys.readouterr().out
    assert main(["check", "fragile", "-k", "api"]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "PASS  fragile-check_env_api"


def test_check_unknown_name_suggests_and_exits_2(plugins, capsys) -> None:
    assert main(["check", "toy_integratr"]) == 2
    err = capsys.readouterr().err
    assert "Did you mean toy_integrator?" in err and "lvspc-broken" in err  # load failures are mentioned too


def test_run_with_an_unknown_model_is_a_usage_error(plugins, capsys, tmp_path) -> None:
    assert main(["run", "--model", "nope", "--env", "toy_track", "--preset", "smoke", "--out", str(tmp_path / "r")]) == 2
    assert "no model named 'nope'" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_console_script_is_installed() -> None:
    script = os.path.join(os.path.dirname(sys.executable), "lvspc")
    out = subprocess.run([script, "--version"], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.startswith("lvspc ")


def test_check_needs_names_or_all(capsys) -> None:
    assert main(["check"]) == 2
    assert main(["check", "--all", "cartpole"]) == 2
    assert "--all" in capsys.readouterr().err


@pytest.mark.slow
def test_train_collects_then_trains_on_the_toy_pair(plugins, capsys, tmp_path) -> None:
    """The pipeline commands reach the perception stage with the paired renderer (smoke sizes, 16×16 toy images)."""
    out = tmp_path / "perception"
    args = ["--model", "toy_integrator", "--env", "toy_track", "--preset", "smoke", "--device", "cpu", "--seed", "1",
            "--set", "perception.trajectories=8", "--set", "perception.steps=5", "--out", str(out)]
    assert main(["train", *args]) == 0
    printed = capsys.readouterr().out
    assert f"ensemble: {out}" in printed and (out / "data").is_dir()
    assert main(["collect", *args[:-1], str(tmp_path / "data")]) == 0
    assert f"dataset: {tmp_path / 'data'}" in capsys.readouterr().out
