"""Files lvspc writes and reads back: written without following links, in formats whose loading can never run code.

Caches and run directories travel between people and machines (a lab's shared disk, a downloaded run), so
nothing written into them may follow a link someone else left there (it would overwrite the file it points
to), and nothing read from them may be a pickle. Every write goes through one of three helpers:
:func:`atomic_write_bytes` (whole files: a fresh temporary file in the same folder, renamed onto the name),
:func:`append_file` (JSON-lines logs) and :func:`exclusive_lock` (run and cache locks); each opens with
``O_NOFOLLOW`` inside a folder opened the same way, and a link there is a :class:`LinkError` naming it.
:func:`own_folder` decides which existing folders an output may go into (those lvspc marked as its own).

:func:`save_tree` / :func:`load_tree` store a nested structure of dicts, lists, tuples, torch tensors, numpy
arrays and plain scalars as ONE safetensors file: every tensor and array is a safetensors entry, and the
structure around them is JSON in the file's metadata header.

Why safetensors rather than ``.npz`` + JSON: its loader only parses a size-checked JSON header and copies raw
bytes (offsets are validated, nothing is evaluated), it keeps torch dtypes numpy lacks (bfloat16, float8), it
is the format torch users already know, and it reads tensors without a zip layer. What it cannot store
(complex128, strings or objects in an array) is refused with a :class:`TypeError` at save time, as is every
other type, instead of being coerced.

An ``OrderedDict`` (a module's ``state_dict()``) comes back as one. Round trips are exact: dtypes (numpy byte order included), shapes, tuples vs lists, int vs float vs bool,
numpy scalars vs Python scalars, and dict keys that are not strings (an optimizer's ``state_dict()`` keys its
``state`` by parameter index). Tensors come back on the CPU, detached; two entries that shared memory come
back as independent copies.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import math
import os
import re
import secrets
import stat
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import torch

try:  # POSIX; elsewhere locks are not taken
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

FORMAT = "lvspc-tree"
VERSION = 1
_TREE_KEY = "lvspc.tree"
_FORMAT_KEY = "lvspc.format"
_Key = str | int | float | bool | None | tuple[Any, ...]


class ArtifactError(ValueError):
    """A file lvspc reads is corrupt, truncated, of an old (pickle-based) format, outside its folder, or fails
    its checksum. The message names the file and what to do about it."""


# --------------------------------------------------------------------------------------------- writes

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
#: The name of a temporary file of :func:`atomic_write_bytes`.
_TEMPORARY = re.compile(r"\..+\.[0-9a-f]{12}\.tmp")
#: What a lock file may hold: nothing, or the note of its last holder (anything else is not lvspc's).
_HOLDER_NOTE = re.compile(rb"(pid \d+)?\s*")


class LinkError(ArtifactError):
    """lvspc was about to write where a symbolic link (or a second hard link) stands: following it could
    overwrite any file the user can write, so the write is refused and nothing is changed."""


def _link_error(path: Path) -> LinkError:
    return LinkError(
        f"{path} is a symbolic link; lvspc never writes through a link (it could overwrite the file it points to): "
        "remove the link, or choose another folder"
    )


@contextlib.contextmanager
def _folder(path: Path) -> Iterator[int]:
    """A descriptor of ``path``'s folder (created if missing), opened without following a link there, so that
    every name used below it stays in that folder."""
    folder = path.parent
    folder.mkdir(parents=True, exist_ok=True)
    try:
        fd = os.open(folder, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC)
    except OSError:
        if folder.is_symlink():
            raise _link_error(folder) from None
        raise
    try:
        yield fd
    finally:
        os.close(fd)


def _open_in(folder: int, path: Path, flags: int) -> int:
    """``os.open`` of ``path.name`` in ``folder`` that never follows a link and refuses a hard-linked file."""
    try:
        fd = os.open(path.name, flags | _NOFOLLOW | _CLOEXEC | os.O_NONBLOCK, 0o666, dir_fd=folder)  # a FIFO never blocks
    except OSError:
        if os.path.islink(path):
            raise _link_error(path) from None
        raise
    info = os.fstat(fd)
    if not stat.S_ISREG(info.st_mode) or info.st_nlink > 1:
        os.close(fd)
        what = "is not a regular file" if not stat.S_ISREG(info.st_mode) else "has another hard link"
        raise LinkError(f"{path} {what}; lvspc writes only files of its own there: remove it, or choose another folder")
    return fd


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a fresh temporary file in the same folder, fsynced and renamed onto it.

    A kill at any moment leaves either the old file or the new one, never a torn one (the temporary file,
    ``.NAME.*.tmp``, is removed on error and swept by the run directory on resume). A link at ``path`` or as
    its folder is a :class:`LinkError`: the rename would replace the link, but a link there means someone
    else chose where lvspc writes.
    """
    path = Path(path)
    with _folder(path) as folder:
        try:
            if stat.S_ISLNK(os.lstat(path.name, dir_fd=folder).st_mode):
                raise _link_error(path)
        except FileNotFoundError:
            pass
        tmp = f".{path.name}.{secrets.token_hex(6)}.tmp"  # as _TEMPORARY reads it
        fd = _open_in(folder, path.with_name(tmp), os.O_WRONLY | os.O_CREAT | os.O_EXCL)
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path.name, src_dir_fd=folder, dst_dir_fd=folder)
        except BaseException as exc:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp, dir_fd=folder)
            if isinstance(exc, OSError) and exc.filename is None:  # a write error (e.g. a full disk) names no file
                raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
            raise


def append_file(path: Path) -> TextIO:
    """``path`` opened for appending text, line-buffered (created if missing); a link there is a :class:`LinkError`."""
    path = Path(path)
    with _folder(path) as folder:
        fd = _open_in(folder, path, os.O_WRONLY | os.O_APPEND | os.O_CREAT)
    return os.fdopen(fd, "a", buffering=1, encoding="utf-8")


class LockHeld(RuntimeError):
    """Another live process holds the lock; ``holder`` is its note (e.g. ``pid 123``), or empty."""

    def __init__(self, path: Path, holder: str) -> None:
        super().__init__(f"{path} is held by {holder or 'another process'}")
        self.holder = holder


@contextlib.contextmanager
def exclusive_lock(path: Path, wait: bool = True) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``path`` for the block, and note this process's pid in it.

    The file is opened ``O_CREAT | O_NOFOLLOW`` and never truncated on open; its content is replaced only once
    the lock is held and only when it is empty or a holder note, so a link, a hard link or a foreign file in
    its place is refused (:class:`LinkError`) and left as it was. With ``wait=False`` a held lock raises
    :class:`LockHeld` at once. The kernel drops the lock when its holder dies: a SIGKILL leaves no stale lock.
    """
    path = Path(path)
    with _folder(path) as folder:
        fd = _open_in(folder, path, os.O_RDWR | os.O_CREAT)
    try:
        if fcntl is not None:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            except BlockingIOError:
                raise LockHeld(path, os.pread(fd, 64, 0).decode(errors="replace").strip()) from None
        if not _HOLDER_NOTE.fullmatch(os.pread(fd, 65, 0)):
            raise LinkError(f"{path} is not an lvspc lock file (it holds other data); remove it, or choose another folder")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the flock


#: The file lvspc writes first into every folder it makes for an output (a run, a sweep, a trained ensemble).
OWNER_MARKER = ".lvspc"


class ForeignFolderError(ArtifactError):
    """An output folder holds files lvspc did not make there; writing into it could replace them."""


def _made_by_lvspc(path: Path) -> bool:
    """A folder lvspc marked, or one holding nothing but such folders (a sweep's ``OUT/<variant>/``)."""
    if not path.is_dir() or path.is_symlink():
        return False
    return (path / OWNER_MARKER).is_file() or all(_made_by_lvspc(p) for p in path.iterdir())


def own_folder(folder: Path, kind: str, made_before_marker: tuple[str, ...] = ()) -> None:
    """Make ``folder`` an lvspc ``kind`` folder, or refuse one that holds someone else's files.

    A missing folder, or one that holds only folders lvspc made (``--out runs/q`` after ``lvspc collect --out
    runs/q/data``; a sweep over runs made at ``OUT/<variant>/seed-<s>``), gets the marker (:data:`OWNER_MARKER`, naming ``kind``) before anything else; any other
    existing one must hold the marker of the same kind, or one of ``made_before_marker`` (what a ``kind``
    folder of an older lvspc, which wrote no marker, always holds), which then gets the marker too. A link
    in it is a :class:`LinkError` before anything is written: the work is refused up front, not halfway.
    """
    folder = Path(folder)
    marker = folder / OWNER_MARKER
    if folder.is_symlink():
        raise _link_error(folder)
    if folder.is_dir():
        link = next((p for p in sorted(folder.iterdir()) if p.is_symlink()), None)
        if link is not None:
            raise _link_error(link)
    if marker.is_file():
        try:
            found = json.loads(marker.read_text()).get("kind")
        except (ValueError, AttributeError):
            found = None
        if found != kind:
            raise ForeignFolderError(f"{folder} holds an lvspc {found or 'folder of unknown kind'}, not a {kind}; choose another --out")
        return
    # A temporary file is another lvspc process writing its marker into this folder at the same moment.
    foreign = [p for p in folder.iterdir() if not (_made_by_lvspc(p) or _TEMPORARY.fullmatch(p.name))] if folder.is_dir() else []
    if foreign and not any((folder / name).is_file() for name in made_before_marker):
        raise ForeignFolderError(
            f"{folder} is not empty and was not made by lvspc (no {OWNER_MARKER} file): writing there could replace "
            "its files; choose another --out, or empty it first"
        )
    atomic_write_bytes(marker, (json.dumps({"kind": kind}) + "\n").encode())


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB blocks (a cached ensemble or dataset can be large)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def contained(root: Path, relative: str) -> Path:
    """``root / relative``, refusing (:class:`ArtifactError`) a path read from a file that leaves ``root``."""
    root = Path(root).resolve()
    target = (root / relative).resolve()
    if not isinstance(relative, str) or not target.is_relative_to(root):
        raise ArtifactError(f"{root}: the path {relative!r} read from a file there points outside it; delete {root}")
    return target


# --------------------------------------------------------------------------------------------- trees

# numpy dtypes safetensors stores (through torch, which views numpy memory without copying)
_NUMPY_KINDS = frozenset("biuf") | {"c"}


def _encode_key(key: Any, where: str) -> Any:
    if isinstance(key, tuple):
        return {"tuple": [_encode_key(k, where) for k in key]}
    if key is None or type(key) in (str, int, float, bool):
        return _scalar(key, where)
    raise TypeError(f"{where}: dict key {key!r} of type {type(key).__name__} cannot be saved (use str, int, float, bool, None or a tuple of them)")


def _scalar(value: str | int | float | bool | None, where: str) -> Any:
    if type(value) is float and not math.isfinite(value):
        return {"float": repr(value)}  # JSON has no NaN/inf; repr gives 'nan', 'inf', '-inf'
    if type(value) is str or value is None:
        return value
    return {type(value).__name__: value}  # tagged, so that 1, 1.0 and True stay distinct


class _Encoder:
    def __init__(self) -> None:
        self.tensors: dict[str, torch.Tensor] = {}
        self._storages: set[int] = set()

    def tensor(self, t: torch.Tensor, where: str) -> str:
        if t.layout != torch.strided or t.is_quantized:
            raise TypeError(f"{where}: a {t.layout} tensor cannot be saved; convert it to a dense tensor")
        if t.dtype == torch.complex128:
            raise TypeError(f"{where}: complex128 tensors cannot be saved (safetensors stores up to complex64)")
        t = t.detach().cpu().contiguous()
        if t.numel() and t.untyped_storage().data_ptr() in self._storages:
            t = t.clone()  # safetensors refuses entries that share memory
        elif t.numel():
            self._storages.add(t.untyped_storage().data_ptr())
        name = f"t{len(self.tensors)}"
        self.tensors[name] = t
        return name

    def array(self, a: np.ndarray, where: str) -> tuple[str, str]:
        if a.dtype.kind not in _NUMPY_KINDS or a.dtype in (np.complex128, np.longdouble, np.clongdouble):
            raise TypeError(f"{where}: numpy arrays of dtype {a.dtype} cannot be saved without pickle")
        native = a.astype(a.dtype.newbyteorder("="), copy=False)
        if not native.flags.c_contiguous:
            native = native.copy(order="C")  # not np.ascontiguousarray: it turns a 0-d array into 1-d
        return self.tensor(torch.from_numpy(native), where), a.dtype.str

    def encode(self, value: Any, where: str) -> Any:
        if isinstance(value, torch.Tensor):
            return {"tensor": self.tensor(value, where)}
        if isinstance(value, np.ndarray):
            name, dtype = self.array(value, where)
            return {"ndarray": name, "dtype": dtype}
        if isinstance(value, np.generic):
            name, dtype = self.array(np.asarray(value), where)
            return {"npscalar": name, "dtype": dtype}
        if value is None or type(value) in (str, int, float, bool):
            return _scalar(value, where)
        if type(value) in (list, tuple):
            return {type(value).__name__: [self.encode(v, f"{where}[{i}]") for i, v in enumerate(value)]}
        if type(value) in (dict, OrderedDict):
            return {"dict" if type(value) is dict else "odict": [[_encode_key(k, where), self.encode(v, f"{where}[{k!r}]")] for k, v in value.items()]}
        raise TypeError(
            f"{where}: {type(value).__module__}.{type(value).__qualname__} cannot be saved; lvspc stores only dicts, "
            "lists, tuples, torch tensors, numpy arrays and str/int/float/bool/None"
        )


def _decode(node: Any, tensors: dict[str, torch.Tensor]) -> Any:
    if node is None or isinstance(node, str):
        return node
    if not isinstance(node, dict) or len(node) not in (1, 2):
        raise ValueError(f"unexpected node {node!r}")
    tag, payload = next(iter(node.items()))
    if tag in ("dict", "odict"):
        items = ((_decode(k, tensors), _decode(v, tensors)) for k, v in payload)
        return dict(items) if tag == "dict" else OrderedDict(items)
    if tag == "list":
        return [_decode(v, tensors) for v in payload]
    if tag == "tuple":
        return tuple(_decode(v, tensors) for v in payload)
    if tag == "tensor":
        return tensors[payload]
    if tag in ("ndarray", "npscalar"):
        array = tensors[payload].numpy().astype(np.dtype(node["dtype"]), copy=False)
        return array[()] if tag == "npscalar" else array
    if tag == "float":
        return float(payload)
    if tag in ("int", "bool") and type(payload).__name__ == tag:
        return payload
    raise ValueError(f"unexpected node {node!r}")


def save_tree(path: Path, tree: Any) -> Path:
    """Write ``tree`` to ``path`` atomically as a safetensors file (see the module docstring)."""
    from safetensors.torch import save

    encoder = _Encoder()
    structure = encoder.encode(tree, "tree")
    metadata = {_FORMAT_KEY: f"{FORMAT}/{VERSION}", _TREE_KEY: json.dumps(structure, separators=(",", ":"))}
    atomic_write_bytes(path, save(encoder.tensors, metadata=metadata))
    return Path(path)


def _describe_foreign(path: Path) -> str:
    with open(path, "rb") as fh:
        head = fh.read(8)
    if head.startswith(b"PK\x03\x04") or head[:1] == b"\x80":
        return "is in the old pickle-based format (torch.save), which lvspc no longer loads because loading it could run code"
    if not head:
        return "is empty"
    return "is truncated or corrupt"


def load_tree(path: Path, remedy: str) -> Any:
    """Read a file written by :func:`save_tree`; anything else is an :class:`ArtifactError` naming the file,
    what is wrong with it and ``remedy`` (e.g. "delete it and retrain"). Nothing in the file is executed."""
    from safetensors import SafetensorError, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), framework="pt", device="cpu") as fh:
            metadata = fh.metadata() or {}
            if metadata.get(_FORMAT_KEY) != f"{FORMAT}/{VERSION}" or _TREE_KEY not in metadata:
                raise ArtifactError(f"{path} is a safetensors file but not an lvspc {FORMAT}/{VERSION} file; {remedy}")
            tensors = {name: fh.get_tensor(name) for name in fh.keys()}
        return _decode(json.loads(metadata[_TREE_KEY]), tensors)
    except FileNotFoundError:
        raise ArtifactError(f"{path} does not exist; {remedy}") from None
    except ArtifactError:
        raise
    except OSError as exc:
        raise ArtifactError(f"{path} cannot be read ({exc.strerror or exc}); {remedy}") from None
    except RecursionError:  # the structure is parsed recursively: Python's recursion limit bounds its depth
        raise ArtifactError(f"{path} nests its structure deeper than lvspc reads (corrupt or crafted); {remedy}") from None
    except (SafetensorError, ValueError, KeyError, TypeError):
        raise ArtifactError(f"{path} {_describe_foreign(path)}; {remedy}") from None
