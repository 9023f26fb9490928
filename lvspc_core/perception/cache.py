"""The trained-ensemble cache on disk: what the code behind an entry is, and listing and clearing entries.

An entry is ``CACHE/perception/MODEL-RENDERER-KEY/`` (the key: :func:`lvspc_core.harness.runner.perception_key`),
holding ``entry.json`` (what it is for, written first), ``data/``, the checkpoint and ``ready.json`` once
trained. The key covers the *source* of the packages that make the data (the simple model's and the
renderer's), not only their versions: an edited renderer in an editable install keeps its version number,
and must still get a new ensemble.
"""

from __future__ import annotations

import datetime as _dt
import functools
import hashlib
import importlib.util
import json
import os
import re
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from lvspc_core.contracts.safe_io import exclusive_lock
from lvspc_core.contracts.specs import LazyFactory, Pairing

ENTRY_FILE = "entry.json"
READY_FILE = "ready.json"
TRAINING_LOCK = "training.lock"


def default_cache_dir() -> Path:
    """``$LVSPC_CACHE``, else ``~/.cache/lvspc`` (a run's ``cache_dir`` setting overrides both)."""
    return Path(os.environ.get("LVSPC_CACHE", Path.home() / ".cache" / "lvspc"))


# --------------------------------------------------------------------------------------------- source digest


def _module_of(obj: Any) -> str | None:
    """The module a factory or function comes from (a ``"module:attr"`` factory names it without importing)."""
    if isinstance(obj, LazyFactory):
        return obj.target.partition(":")[0]
    while isinstance(obj, functools.partial):
        obj = obj.func
    found = getattr(obj, "__module__", None)
    return found if isinstance(found, str) else None


def _package_files(top: str) -> list[tuple[str, Path]]:
    """Every file of the top-level package ``top`` (sources and data such as meshes; no bytecode), by its
    name inside the package; a single-module ``top`` is its one file."""
    try:
        spec = importlib.util.find_spec(top)
    except (ImportError, ValueError):  # e.g. __main__ of a script: no files to name
        return []
    if spec is None:
        return []
    if not spec.submodule_search_locations:  # a single module, or a built-in one (no file)
        origin = Path(spec.origin) if spec.origin else None
        return [(origin.name, origin)] if origin is not None and origin.is_file() else []
    files = []
    for root in map(Path, spec.submodule_search_locations):
        files += [
            (f"{top}/{p.relative_to(root).as_posix()}", p)
            for p in root.rglob("*")
            if p.is_file() and "__pycache__" not in p.parts and p.suffix != ".pyc"
        ]
    return sorted(files)


def data_modules(pairing: Pairing) -> list[str]:
    """The modules whose code makes the training data: the renderer's factory and the model's functions."""
    model = pairing.model
    sources: Iterable[Callable[..., Any]] = (
        pairing.renderer.factory, model.dynamics, model.sample_states, model.sample_rollout_inputs,
    )
    return sorted({m for m in map(_module_of, sources) if m is not None})


def with_plugin_dependencies(tops: Iterable[str]) -> set[str]:
    """``tops`` and the top-level packages of every lvspc plugin distribution they require, transitively.

    A model or renderer can be built from another plugin's code (a second model of a scene drawn with the
    first model's renderer): an edit there changes the data too, so its files belong in the key. Only plugin
    distributions (those with an ``lvspc`` entry point) are followed, never the core or third-party libraries.
    """
    distributions = metadata.packages_distributions()
    plugins = {_normalised(ep.dist.name) for ep in metadata.entry_points(group="lvspc") if ep.dist is not None}
    tops_of: dict[str, set[str]] = {}
    for top, names in distributions.items():
        for name in names:
            tops_of.setdefault(_normalised(name), set()).add(top)
    found = set(tops)
    pending = [_normalised(name) for top in found for name in distributions.get(top, ())]
    seen: set[str] = set()
    while pending:
        dist = pending.pop()
        if dist in seen:
            continue
        seen.add(dist)
        for requirement in metadata.requires(dist) or ():
            name = _normalised(re.split(r"[\s;<>=!~\[(]", requirement, maxsplit=1)[0])
            if name in plugins and "extra ==" not in requirement:
                found |= tops_of.get(name, set())
                pending.append(name)
    return found


def _normalised(distribution: str) -> str:
    return re.sub(r"[-_.]+", "-", distribution).lower()


def source_digest(modules: Iterable[str]) -> str:
    """sha256 over the files of the top-level packages of ``modules`` and of the plugins they build on
    (:func:`with_plugin_dependencies`; their paths relative to the package and their bytes), so that any edit
    to the code that makes the data changes it."""
    digest = hashlib.sha256()
    for top in sorted(with_plugin_dependencies(m.partition(".")[0] for m in modules)):
        for name, path in _package_files(top):
            digest.update(f"{name}\0".encode())
            digest.update(hashlib.sha256(path.read_bytes()).digest())
    return digest.hexdigest()


# --------------------------------------------------------------------------------------------- entries


@dataclass(frozen=True)
class CacheEntry:
    """One folder of the cache, as ``lvspc cache list`` shows it."""

    path: Path
    key: str
    model: str
    env: str
    size_bytes: int
    ready: bool
    created: str


def entry_description(pairing: Pairing, key: str) -> dict[str, str]:
    """What ``entry.json`` records about an entry when its training starts."""
    created = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    return {"key": key, "model": pairing.model.name, "renderer": pairing.renderer.name, "env": pairing.env.id, "created": created}


def _size(folder: Path) -> int:
    return sum(p.lstat().st_size for p in folder.rglob("*") if p.is_file() and not p.is_symlink())


def _describe(folder: Path) -> CacheEntry:
    try:
        recorded = json.loads((folder / ENTRY_FILE).read_text())
    except (OSError, ValueError):
        recorded = {}  # an entry of an older lvspc, or one whose entry.json is damaged: its name still says enough
    recorded = recorded if isinstance(recorded, dict) else {}
    name_parts = folder.name.split("-")
    created = recorded.get("created") or _dt.datetime.fromtimestamp(folder.lstat().st_mtime, _dt.UTC).isoformat(timespec="seconds")
    return CacheEntry(
        path=folder,
        key=str(recorded.get("key") or name_parts[-1]),
        model=str(recorded.get("model") or name_parts[0]),
        env=str(recorded.get("env") or "?"),
        size_bytes=0 if folder.is_symlink() else _size(folder),
        ready=(folder / READY_FILE).is_file() and not folder.is_symlink(),
        created=str(created),
    )


def list_entries(cache: Path) -> list[CacheEntry]:
    """Every entry under ``cache/perception``, oldest first."""
    root = Path(cache) / "perception"
    folders = sorted(p for p in root.iterdir() if p.is_dir() or p.is_symlink()) if root.is_dir() else []
    return sorted((_describe(f) for f in folders), key=lambda e: (e.created, e.path.name))


def remove_entry(entry: CacheEntry) -> None:
    """Delete an entry's folder; :class:`~lvspc_core.contracts.safe_io.LockHeld` while a process is training it. A link
    standing as an entry is removed itself, never what it points to."""
    if entry.path.is_symlink():
        entry.path.unlink()
        return
    with exclusive_lock(entry.path / TRAINING_LOCK, wait=False):
        shutil.rmtree(entry.path)
