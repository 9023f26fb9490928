"""safe_io's writers: no write follows a link, a lock never truncates what stands in its place, an output folder
is lvspc's only when it says so. The end-to-end cases (a run, a cache entry, the CLI) are in test_reliability.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from lvspc_core.contracts.safe_io import (
    OWNER_MARKER,
    ForeignFolderError,
    LinkError,
    LockHeld,
    append_file,
    atomic_write_bytes,
    exclusive_lock,
    own_folder,
)


def test_atomic_write_replaces_a_file_and_leaves_no_temporary(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "f.json"
    atomic_write_bytes(path, b"one")
    atomic_write_bytes(path, b"two")
    assert path.read_bytes() == b"two"
    assert sorted(p.name for p in path.parent.iterdir()) == ["f.json"]
    assert path.stat().st_mode & 0o777 == 0o666 & ~_umask()  # readable by others, as open() would make it


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_atomic_write_refuses_a_link_as_the_file_or_its_folder(tmp_path: Path, victim: Path) -> None:
    link = tmp_path / "f.json"
    link.symlink_to(victim)
    with pytest.raises(LinkError, match=f"{link} is a symbolic link"):
        atomic_write_bytes(link, b"overwritten")
    folder = tmp_path / "episodes"
    folder.symlink_to(victim.parent)
    with pytest.raises(LinkError, match=f"{folder} is a symbolic link"):
        atomic_write_bytes(folder / victim.name, b"overwritten")
    assert victim.read_text() == "precious\n" and link.is_symlink()
    assert sorted(p.name for p in victim.parent.iterdir()) == ["precious.txt"]  # no temporary left there either


def test_appends_refuse_links_and_hard_links(tmp_path: Path, victim: Path) -> None:
    log = tmp_path / "run.log"
    with append_file(log) as fh:
        fh.write("a\n")
    with append_file(log) as fh:
        fh.write("b\n")
    assert log.read_text() == "a\nb\n"
    link = tmp_path / "training.jsonl"
    link.symlink_to(victim)
    with pytest.raises(LinkError, match=f"{link} is a symbolic link"):
        append_file(link)
    hard = tmp_path / "metrics.jsonl"
    os.link(victim, hard)
    with pytest.raises(LinkError, match="has another hard link"):
        append_file(hard)
    assert victim.read_text() == "precious\n"


def test_a_lock_refuses_links_and_foreign_files_and_never_truncates_them(tmp_path: Path, victim: Path) -> None:
    link = tmp_path / ".lock"
    link.symlink_to(victim)
    with pytest.raises(LinkError, match=f"{link} is a symbolic link"), exclusive_lock(link):
        pass
    foreign = tmp_path / "notes.lock"
    foreign.write_text("my notes, not a lock\n")
    with pytest.raises(LinkError, match="not an lvspc lock file"), exclusive_lock(foreign):
        pass
    hard = tmp_path / "hard.lock"
    os.link(victim, hard)
    with pytest.raises(LinkError, match="has another hard link"), exclusive_lock(hard):
        pass
    assert victim.read_text() == "precious\n" and foreign.read_text() == "my notes, not a lock\n"


def test_a_held_lock_names_its_holder_and_is_released_on_exit(tmp_path: Path) -> None:
    lock = tmp_path / ".lock"
    holder = subprocess.Popen(
        [sys.executable, "-c", "import sys, time; from lvspc_core.contracts.safe_io import exclusive_lock\n"
         f"with exclusive_lock({str(lock)!r}):\n    print('held', flush=True); sys.stdin.read()"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )
    try:
        assert holder.stdout is not None and holder.stdout.readline() == "held\n"
        with pytest.raises(LockHeld) as busy, exclusive_lock(lock, wait=False):
            pass
        assert busy.value.holder == f"pid {holder.pid}"
    finally:
        holder.communicate("", timeout=60)
    with exclusive_lock(lock, wait=False):  # released when its holder exits
        assert lock.read_text() == f"pid {os.getpid()}"


def test_an_output_folder_is_owned_only_when_lvspc_made_it(tmp_path: Path) -> None:
    new = tmp_path / "new"
    own_folder(new, "run")
    assert json.loads((new / OWNER_MARKER).read_text()) == {"kind": "run"}
    (new / "config.json").write_text("{}")
    own_folder(new, "run")  # its own folder, again
    with pytest.raises(ForeignFolderError, match="holds an lvspc run, not a sweep"):
        own_folder(new, "sweep")

    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / ".lvspc.0123456789ab.tmp").write_text("")  # another process writing the marker at this moment
    own_folder(empty, "run")
    assert (empty / OWNER_MARKER).is_file()

    parent = tmp_path / "q"
    own_folder(parent / "data", "dataset")
    own_folder(parent, "ensemble")  # holding only a folder lvspc made
    assert (parent / OWNER_MARKER).is_file()
    sweep = tmp_path / "sweep"
    own_folder(sweep / "full" / "seed-0", "run")  # a run made where a sweep puts it, before the sweep
    own_folder(sweep, "sweep")

    mixed = tmp_path / "mixed"
    own_folder(mixed / "data", "dataset")
    (mixed / "notes").mkdir()
    (mixed / "notes" / "todo.txt").write_text("mine")  # one of the user's beside it
    with pytest.raises(ForeignFolderError, match="not made by lvspc"):
        own_folder(mixed, "ensemble")

    foreign = tmp_path / "proj"
    foreign.mkdir()
    (foreign / "config.json").write_text("mine")
    with pytest.raises(ForeignFolderError, match=f"{foreign} is not empty and was not made by lvspc"):
        own_folder(foreign, "run", made_before_marker=("state.safetensors",))
    assert sorted(p.name for p in foreign.iterdir()) == ["config.json"]

    (foreign / "state.safetensors").write_bytes(b"")  # a run of an older lvspc: recognised, and marked now
    own_folder(foreign, "run", made_before_marker=("state.safetensors",))
    assert (foreign / OWNER_MARKER).is_file() and (foreign / "config.json").read_text() == "mine"


def test_an_owned_folder_with_a_link_in_it_is_refused_before_anything_is_written(tmp_path: Path, victim: Path) -> None:
    folder = tmp_path / "run"
    own_folder(folder, "run")
    (folder / "summary.json").symlink_to(victim)
    with pytest.raises(LinkError, match=f"{folder / 'summary.json'} is a symbolic link"):
        own_folder(folder, "run")
    linked = tmp_path / "linked"
    linked.symlink_to(victim.parent, target_is_directory=True)
    with pytest.raises(LinkError, match=f"{linked} is a symbolic link"):
        own_folder(linked, "run")
    assert sorted(p.name for p in victim.parent.iterdir()) == ["precious.txt"]


def test_a_marker_being_written_by_another_process_is_not_a_foreign_file(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from lvspc_core.contracts import safe_io

    renamed: list[str] = []
    replace = os.replace
    monkeypatch.setattr(os, "replace", lambda src, dst, **kw: (renamed.append(src), replace(src, dst, **kw))[1])
    own_folder(tmp_path / "run", "run")
    assert len(renamed) == 1 and safe_io._TEMPORARY.fullmatch(renamed[0]), renamed
