"""``lvspc run`` refuses a component that breaks its contract before it collects data or trains anything."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from lvspc_core.cli import main
from lvspc_core.config import resolve_config
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.harness.preflight import preflight
from lvspc_core.perception.ensemble import check_image_size

#: The toys, except that the model's dynamics return the position only: 1 entry where the state has 2.
SHORT_DYNAMICS = """
import dataclasses

from lvspc_core import hookimpl
from lvspc_core.testing.toys import ToyPlugin, toy_dynamics, toy_model


def position_only(z, u, rho):
    return toy_dynamics(z, u, rho)[0]


class Plugin(ToyPlugin):
    @hookimpl
    def lvspc_register_models(self):
        return [dataclasses.replace(toy_model(), dynamics=position_only)]


plugin = Plugin()
"""


def test_run_stops_at_a_broken_model_with_the_checks_message(fake_dist, tmp_path: Path, capsys) -> None:
    fake_dist("lvspc-short", "0.1.0", {"short": "preflight_short_plugin:plugin"}, {"preflight_short_plugin": SHORT_DYNAMICS})
    out, cache = tmp_path / "run", tmp_path / "cache"
    code = main(["run", "--model", "toy_integrator", "--env", "toy_track", "--preset", "smoke", "--device", "cpu",
                 "--set", f"cache_dir={cache}", "--out", str(out), "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip()
    assert re.match(r"lvspc run: FAIL\s+toy_integrator-check_model_shapes: .*dynamics returned shape \(1, 1\)", err)
    assert "`lvspc check toy_integrator toy_track-v0` runs every contract check" in err and "nothing was trained" in err
    assert len(err.splitlines()) == 1
    assert not out.exists() and not cache.exists()


def test_a_sound_pairing_passes(toy_registry) -> None:
    preflight(toy_registry, resolve_config("smoke", overrides={"model": "toy_integrator", "env": "toy_track"}))


@pytest.mark.parametrize(
    ("side", "preset", "message"),
    [
        (8, "smoke", "8x8 images are too small for the perception CNN: its 4 stride-2 convolutions need at least 16"),
        (512, "paper", "512x512 images give the perception CNN a first fully connected layer of 537 M weights"),
    ],
)
def test_image_sizes_the_cnn_cannot_take(side: int, preset: str, message: str) -> None:
    # paper: 256 channels x (512 / 2**4)**2 positions x 2048 units = 536,870,912 weights
    with pytest.raises(ValueError, match=message):
        check_image_size(ImageSpec(side, side), resolve_config(preset).perception)


@pytest.mark.parametrize(("side", "preset"), [(16, "paper"), (64, "paper"), (256, "paper"), (512, "quick")])
def test_image_sizes_the_cnn_takes(side: int, preset: str) -> None:
    check_image_size(ImageSpec(side, side), resolve_config(preset).perception)
