"""The cache key of a model drawn with another plugin's code covers that code: the installed free ends are drawn
with the rigid link's renderer, so an edit to it must give their ensembles a new cache key."""

from __future__ import annotations

from pathlib import Path

import pytest

from lvspc_core.perception import cache


def test_the_key_covers_the_plugins_the_free_ends_build_on() -> None:
    assert cache.with_plugin_dependencies({"lvspc_free_ends"}) == {"lvspc_free_ends", "lvspc_rigid_link", "lvspc_rope"}
    assert cache.with_plugin_dependencies({"lvspc_rigid_link"}) == {"lvspc_rigid_link"}  # it builds on no plugin


def test_an_edit_to_the_rigid_link_renderer_changes_the_free_ends_key(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    before = cache.source_digest(["lvspc_free_ends.renderer"])
    real = cache._package_files
    edited = tmp_path / "renderer.py"

    def with_an_edit(top: str) -> list[tuple[str, Path]]:
        files = real(top)
        if top != "lvspc_rigid_link":
            return files
        name, path = next((n, p) for n, p in files if n.endswith("/renderer.py"))
        edited.write_bytes(path.read_bytes() + b"\n# edited\n")
        return [(n, edited if n == name else p) for n, p in files]

    monkeypatch.setattr(cache, "_package_files", with_an_edit)
    assert cache.source_digest(["lvspc_free_ends.renderer"]) != before
