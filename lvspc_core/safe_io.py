"""Files lvspc writes and reads back, in formats whose loading can never run code.

Caches and run directories travel between people and machines (a lab's shared disk, a downloaded run), so
nothing read from them may be a pickle. :func:`save_tree` / :func:`load_tree` store a nested structure of
dicts, lists, tuples, torch tensors, numpy arrays and plain scalars as ONE safetensors file: every tensor and
array is a safetensors entry, and the structure around them is JSON in the file's metadata header.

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
import tempfile
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import torch

FORMAT = "lvspc-tree"
VERSION = 1
_TREE_KEY = "lvspc.tree"
_FORMAT_KEY = "lvspc.format"
_Key = str | int | float | bool | None | tuple[Any, ...]


class ArtifactError(ValueError):
    """A file lvspc reads is corrupt, truncated, of an old (pickle-based) format, outside its folder, or fails
    its checksum. The message names the file and what to do about it."""


# --------------------------------------------------------------------------------------------- atomic files


def _file_mode() -> int:
    """The mode ``open()`` would give a new file (mkstemp's is 0600: results must be readable by others)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


_MODE = _file_mode()


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; when the block ends, fsync it and rename it onto ``path``.

    A kill at any moment leaves either the old file or the new one, never a torn one (the temporary file,
    ``.NAME.*.tmp``, is removed on error and swept by the run directory on resume).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb+") as fh:
            os.fchmod(fh.fileno(), _MODE)
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        Path(tmp).unlink(missing_ok=True)
        if exc.filename is None:  # a write error (e.g. a full disk) names no file: name the one being written
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def atomic_write_bytes(path: Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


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
    from safetensors.torch import save_file

    encoder = _Encoder()
    structure = encoder.encode(tree, "tree")
    metadata = {_FORMAT_KEY: f"{FORMAT}/{VERSION}", _TREE_KEY: json.dumps(structure, separators=(",", ":"))}
    with atomic_path(path) as tmp:
        save_file(encoder.tensors, tmp, metadata=metadata)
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
