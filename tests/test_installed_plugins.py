"""The repository's own plugins, as installed by ./dev: every one loads in strict mode and is wired by name."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

from lvspc_core.contracts.registry import load_plugins

SIMULATORS = ("mujoco", "pybullet", "pybullet_data")


def test_repository_plugins_load_strictly_and_pair() -> None:
    registry = load_plugins(strict=True)
    assert registry.failures == []
    assert {"cartpole", "elastic_pendulum", "rigid_link", "free_ends"} <= set(registry.names("model"))
    assert {"tether-v2", "tether-v1", "rope-v0"} <= set(registry.names("env"))
    tether = registry.pairing("cartpole", "tether")
    assert tether.env.id == "tether-v2"  # the bare name is the latest version
    previous = registry.pairing("cartpole", "tether-v1").cost  # each version has its own cost, filed by version
    assert (previous.id, tether.cost.id) == ("tether-v1/cartpole", "tether-v2/cartpole")
    assert dataclasses.replace(previous, env_version=2) == tether.cost  # the same designed cost on both
    assert registry.pairing("cartpole", "tether", cost="cartpole_paper").cost.id == "tether-v2/cartpole_paper"
    assert tether.renderer.camera == tether.env.camera == "tether/front"
    assert tether.cost.beta_max == 2.0
    elastic = registry.pairing("elastic_pendulum", "tether")  # the tether's second simple model
    assert (elastic.cost.id, elastic.renderer.camera) == ("tether-v2/elastic_pendulum", "tether/front")
    rope = registry.pairing("rigid_link", "rope-v0")
    assert rope.renderer.image_spec == rope.env.image_spec
    assert rope.model.parameter_dim == 0 and rope.cost.beta_max == 30.0  # the paper's 1000 in metres (lvspc_rope/cost.py)
    free = registry.pairing("free_ends", "rope-v0")  # the rope's second model: the same cameras, the same costs
    assert free.renderer.camera == rope.renderer.camera and free.cost.id == "rope-v0/free_ends"
    assert (free.cost.beta_max, free.cost.temperature) == (rope.cost.beta_max, rope.cost.temperature)
    versions = registry.versions()
    assert {"lvspc-cartpole", "lvspc-elastic-pendulum", "lvspc-tether", "lvspc-rigid-link", "lvspc-rope", "lvspc-free-ends"} <= set(versions)


LIST_AND_REPORT = f"""
import sys
from lvspc_core.cli import main
code = main(["plugins", "--json"])
print("SIMULATORS", sorted(m for m in sys.modules if m.split(".")[0] in {SIMULATORS!r}), file=sys.stderr)
sys.exit(code)
"""


def test_listing_plugins_imports_no_simulator_and_prints_no_banner() -> None:
    """Env factories are ``"module:attr"`` strings, so the envs' MuJoCo and PyBullet modules stay unimported."""
    done = subprocess.run([sys.executable, "-c", LIST_AND_REPORT], capture_output=True, text=True, timeout=300, check=True)
    listed = json.loads(done.stdout)
    envs = {c["name"] for c in listed["components"] if c["kind"] == "env"}
    assert {"tether", "rope", "rope_armless_deep"} <= envs and listed["failures"] == []
    assert "SIMULATORS []" in done.stderr.splitlines()
    assert "pybullet build time" not in done.stdout + done.stderr
