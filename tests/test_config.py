"""Run configuration: presets, resolution order (preset → TOML → options), and errors that name the field."""

from __future__ import annotations

from pathlib import Path

import pytest
from pydantic import ValidationError
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import (
    PRESETS,
    ConfigError,
    RunConfig,
    config_to_dict,
    load_toml,
    resolve_config,
)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_every_preset_validates_and_round_trips(preset: str) -> None:
    config = resolve_config(preset=preset)
    assert config.preset == preset
    assert RunConfig.model_validate(config_to_dict(config)) == config


def test_defaults_are_the_papers_values() -> None:
    paper = resolve_config(preset="paper")
    assert (paper.mppi.samples, paper.mppi.horizon) == (1000, 40)
    assert paper.gp.inducing_points == 200 and paper.gp.lr == pytest.approx(1e-2)
    assert paper.perception.lr == pytest.approx(1e-3) and paper.perception.members == 10
    assert paper.episodes == 20 and paper.beta_ramp_episodes == 10


def test_smoke_preset_is_small() -> None:
    smoke = resolve_config(preset="smoke")
    assert smoke.perception.trajectories * smoke.perception.steps <= 1000
    assert smoke.mppi.samples < 100 and smoke.episodes <= 2


def test_toml_file_overrides_the_preset_and_options_override_the_file(tmp_path: Path) -> None:
    file = tmp_path / "run.toml"
    file.write_text('preset = "smoke"\nseed = 3\n[mppi]\nsamples = 32\nhorizon = 7\n')
    from_file = resolve_config(file=file)
    assert from_file.preset == "smoke" and from_file.seed == 3
    assert (from_file.mppi.samples, from_file.mppi.horizon) == (32, 7)
    assert from_file.perception.members == PRESETS["smoke"]["perception"]["members"]  # the rest of the preset stays
    overridden = resolve_config(file=file, overrides={"seed": 9, "mppi.samples": 48, "episodes": None})
    assert (overridden.seed, overridden.mppi.samples, overridden.mppi.horizon) == (9, 48, 7)
    assert overridden.episodes == PRESETS["smoke"]["episodes"]  # None means "not given"


def test_explicit_preset_beats_the_files(tmp_path: Path) -> None:
    file = tmp_path / "run.toml"
    file.write_text('preset = "smoke"\n')
    assert resolve_config(file=file, overrides={"preset": "paper"}).preset == "paper"
    assert resolve_config().preset == "quick"


@pytest.mark.parametrize(
    ("overrides", "field"),
    [
        ({"mppi.samples": 0}, "mppi.samples"),
        ({"variant": "half"}, "variant"),
        ({"device": "tpu"}, "device"),
        ({"gp.inducing": 10}, "gp.inducing"),
        ({"perception.lr": -1.0}, "perception.lr"),
    ],
)
def test_invalid_values_name_the_dotted_field_and_value(overrides: dict, field: str) -> None:
    with pytest.raises(ConfigError) as err:
        resolve_config(overrides=overrides)
    message = str(err.value)
    assert field in message and repr(next(iter(overrides.values()))) in message


def test_sysid_window_must_fit_in_the_episode() -> None:
    with pytest.raises(ConfigError, match="sysid.window"):
        resolve_config(preset="smoke", overrides={"max_steps": 5})
    assert resolve_config(preset="smoke", overrides={"max_steps": 6}).max_steps == 6


def test_unknown_preset_and_bad_files_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown preset"):
        resolve_config(preset="fast")
    with pytest.raises(ConfigError, match="does not exist"):
        load_toml(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("mppi = [")
    with pytest.raises(ConfigError, match="not valid TOML"):
        resolve_config(file=bad)


def test_configs_are_frozen() -> None:
    config = resolve_config(preset="smoke")
    with pytest.raises(ValidationError, match="frozen"):
        config.seed = 4  # type: ignore[misc]


@settings(max_examples=25, deadline=None)
@given(samples=st.integers(1, 5000), horizon=st.integers(1, 200), seed=st.integers(0, 2**31))
def test_valid_dotted_overrides_land_where_they_say(samples: int, horizon: int, seed: int) -> None:
    config = resolve_config(preset="quick", overrides={"mppi.samples": samples, "mppi.horizon": horizon, "seed": seed})
    assert (config.mppi.samples, config.mppi.horizon, config.seed) == (samples, horizon, seed)
    assert config.mppi.temperature == RunConfig().mppi.temperature
