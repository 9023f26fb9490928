"""The repository's own plugins, as installed by ./dev: every one loads in strict mode and is wired by name."""

from __future__ import annotations

from lvspc_core.plugins import load_plugins


def test_repository_plugins_load_strictly_and_pair() -> None:
    registry = load_plugins(strict=True)
    assert registry.failures == []
    assert {"cartpole", "rigid_link"} <= set(registry.names("model"))
    assert {"tether", "rope"} <= set(registry.names("env"))
    tether = registry.pairing("cartpole", "tether")
    assert tether.renderer.camera == tether.env.camera == "tether/front"
    assert tether.cost.beta_max == 2.0
    rope = registry.pairing("rigid_link", "rope")
    assert rope.renderer.image_spec == rope.env.image_spec
    assert rope.model.parameter_dim == 0 and rope.cost.beta_max == 30.0  # the paper's 1000 in metres (lvspc_rope/cost.py)
    versions = registry.versions()
    assert {"lvspc-cartpole", "lvspc-tether", "lvspc-rigid-link", "lvspc-rope"} <= set(versions)
