"""Shared fixtures of the core's tests: fake installed distributions, an isolated toy registry, one torch thread."""

from __future__ import annotations

import importlib
import importlib.metadata as md
import sys
import textwrap
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pytest
import torch

from lvspc_core.contracts.registry import Provider, Registry, load_plugins
from lvspc_core.testing.toys import ToyPlugin

FakeDist = Callable[..., md.Distribution]


@pytest.fixture(scope="module")
def one_torch_thread() -> Iterator[None]:
    """Small-op workloads: a second intra-op thread only adds synchronisation (docs/performance.md, the GP fit)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture
def victim(tmp_path: Path) -> Path:
    """A file of the user's that a planted link points to: it must never change."""
    path = tmp_path / "elsewhere" / "precious.txt"
    path.parent.mkdir()
    path.write_text("precious\n")
    return path


@pytest.fixture
def toy_registry() -> Registry:
    """The four toys, registered through the hooks in a registry that sees no installed plugin."""
    return load_plugins(strict=True, entry_points=[], extra=[(ToyPlugin(), Provider("toy", "toy-dist", "0.0", "toy"))])


@pytest.fixture
def site_dir(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Iterator[Path]:
    """A directory on sys.path (and importable) where tests write fake distributions and their modules.

    ``monkeypatch`` puts it first on sys.path and restores sys.path afterwards; the modules imported from it
    are dropped here so that the next test's fakes of the same name are imported afresh.
    """
    root = tmp_path / "site"
    root.mkdir()
    monkeypatch.syspath_prepend(str(root))
    before = set(sys.modules)
    try:
        yield root
    finally:
        for name in set(sys.modules) - before:
            module = sys.modules.get(name)
            if module is not None and str(getattr(module, "__file__", "") or "").startswith(str(root)):
                del sys.modules[name]
        importlib.invalidate_caches()


@pytest.fixture
def fake_dist(site_dir: Path) -> FakeDist:
    """Write ``<name>-<version>.dist-info`` with ``lvspc`` entry points, plus module sources; return the dist.

    This is what ``pip install`` leaves behind, so discovery sees it exactly as an installed plugin.
    """

    def make(name: str, version: str, entry_points: Mapping[str, str], modules: Mapping[str, str]) -> md.Distribution:
        for module, source in modules.items():
            (site_dir / f"{module}.py").write_text(textwrap.dedent(source))
        info = site_dir / f"{name.replace('-', '_')}-{version}.dist-info"
        info.mkdir()
        (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
        lines = "\n".join(f"{k} = {v}" for k, v in entry_points.items())
        (info / "entry_points.txt").write_text(f"[lvspc]\n{lines}\n")
        importlib.invalidate_caches()
        return md.PathDistribution(info)

    return make


@pytest.fixture(autouse=True)
def _no_ambient_strict_mode(monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests load deliberately broken plugins; a strict mode set by the caller's shell must not leak in."""
    monkeypatch.delenv("LVSPC_STRICT_PLUGINS", raising=False)
    monkeypatch.delenv("LVSPC_PREFER", raising=False)
