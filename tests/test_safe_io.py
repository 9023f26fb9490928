"""safe_io: trees round-trip exactly (types, dtypes, shapes, keys), nothing else is accepted or loaded."""

from __future__ import annotations

import math
import pickle
import random
from collections import OrderedDict
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from lvspc_core.contracts.safe_io import ArtifactError, contained, load_tree, save_tree, sha256_file

NUMPY_DTYPES = [np.bool_, np.uint8, np.int8, np.int16, np.uint16, np.int32, np.uint32, np.int64, np.uint64,
                np.float16, np.float32, np.float64, np.complex64, np.dtype(">f8"), np.dtype(">i4")]
TORCH_DTYPES = [torch.bool, torch.uint8, torch.int8, torch.int16, torch.int32, torch.int64, torch.float16,
                torch.bfloat16, torch.float32, torch.float64, torch.complex64]


def assert_same(a: Any, b: Any) -> None:
    """Exact equality including Python types, dtypes, shapes and NaN positions."""
    assert type(a) is type(b), (a, b)
    if isinstance(a, torch.Tensor):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert a.numpy().tobytes() == b.numpy().tobytes() if a.dtype != torch.bfloat16 else torch.equal(a, b)
    elif isinstance(a, np.ndarray | np.generic):
        assert a.dtype == b.dtype and a.shape == b.shape
        assert np.asarray(a).tobytes() == np.asarray(b).tobytes()
    elif isinstance(a, dict):
        assert list(a) == list(b) and [type(k) for k in a] == [type(k) for k in b]
        for k in a:
            assert_same(a[k], b[k])
    elif isinstance(a, list | tuple):
        assert len(a) == len(b)
        for x, y in zip(a, b):
            assert_same(x, y)
    elif isinstance(a, float) and math.isnan(a):
        assert math.isnan(b)
    else:
        assert a == b


scalars = st.one_of(st.none(), st.booleans(), st.integers(min_value=-(2**80), max_value=2**80),
                    st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=8))
keys = st.one_of(st.text(max_size=6), st.integers(-5, 1000), st.booleans(), st.none(),
                 st.tuples(st.integers(0, 3), st.text(max_size=3)))
arrays = st.sampled_from(NUMPY_DTYPES).flatmap(lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)))


def _tensor(dtype: torch.dtype, shape: list[int], seed: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    if dtype.is_floating_point or dtype.is_complex:
        return torch.zeros(shape, dtype=dtype).normal_(generator=g)
    return torch.randint(0, 2 if dtype == torch.bool else 100, shape, generator=g).to(dtype)


tensors = st.builds(_tensor, st.sampled_from(TORCH_DTYPES), st.lists(st.integers(0, 3), max_size=3), st.integers(0, 2**31))
leaves = st.one_of(scalars, arrays, tensors, st.sampled_from(NUMPY_DTYPES[:12]).map(lambda dt: np.dtype(dt).type(1)))
trees = st.recursive(leaves, lambda children: st.one_of(
    st.lists(children, max_size=4), st.lists(children, max_size=4).map(tuple),
    st.dictionaries(keys, children, max_size=4), st.dictionaries(keys, children, max_size=3).map(OrderedDict)), max_leaves=12)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(tree=trees)
def test_round_trip_is_exact(tmp_path: Path, tree: Any) -> None:
    path = save_tree(tmp_path / "tree.safetensors", tree)
    assert_same(tree, load_tree(path, "rerun"))


def test_optimizer_rng_states_and_a_large_uint8_buffer_round_trip(tmp_path: Path) -> None:
    model = torch.nn.Linear(3, 2)
    opt = torch.optim.Adam(model.parameters(), lr=0.01)
    model(torch.randn(4, 3)).sum().backward()
    opt.step()
    buffer = np.random.default_rng(0).integers(0, 256, (200, 3, 64, 64), dtype=np.uint8)
    tree = {"opt": opt.state_dict(), "module": model.state_dict(), "python": random.getstate(), "numpy": np.random.get_state(),
            "generator": np.random.default_rng(3).bit_generator.state, "torch": torch.get_rng_state(), "buffer": buffer}
    out = load_tree(save_tree(tmp_path / "s", tree), "rerun")
    assert_same(tree, out)
    assert sorted(out["opt"]["state"]) == [0, 1]
    opt2 = torch.optim.Adam(torch.nn.Linear(3, 2).parameters())
    opt2.load_state_dict(out["opt"])  # torch accepts what came back
    random.setstate(out["python"])
    assert (tmp_path / "s").stat().st_size < buffer.nbytes + 100_000  # stored raw, no text encoding


@pytest.mark.parametrize("bad", [object(), {1.5j: 1}, np.array(["a"]), np.array([1], dtype=object), {"k": {1, 2}},
                                 torch.zeros(2, dtype=torch.complex128), np.zeros(2, np.complex128), Path("x")])
def test_anything_else_is_a_type_error_naming_where(tmp_path: Path, bad: Any) -> None:
    with pytest.raises(TypeError, match="tree"):
        save_tree(tmp_path / "x", {"a": [bad]})
    assert not list(tmp_path.iterdir())  # nothing half-written is left


class _Exploit:
    def __reduce__(self) -> tuple[Any, ...]:
        return (Path.touch, (Path(self.marker),))  # type: ignore[attr-defined]


def test_pickles_and_torch_save_files_are_refused_unrun(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    exploit = _Exploit()
    exploit.marker = str(marker)  # type: ignore[attr-defined]
    (tmp_path / "a.pkl").write_bytes(pickle.dumps(exploit))
    torch.save({"x": exploit}, tmp_path / "b.pt")
    for name in ("a.pkl", "b.pt"):
        with pytest.raises(ArtifactError, match="old pickle-based format.*; retrain"):
            load_tree(tmp_path / name, "retrain")
    assert not marker.exists()


def test_truncated_missing_and_foreign_safetensors_files(tmp_path: Path) -> None:
    path = save_tree(tmp_path / "t", {"x": torch.ones(100)})
    (tmp_path / "cut").write_bytes(path.read_bytes()[:40])
    with pytest.raises(ArtifactError, match="cut is truncated or corrupt; rerun"):
        load_tree(tmp_path / "cut", "rerun")
    with pytest.raises(ArtifactError, match="does not exist"):
        load_tree(tmp_path / "none", "rerun")
    from safetensors.torch import save_file

    save_file({"x": torch.ones(2)}, tmp_path / "foreign")
    with pytest.raises(ArtifactError, match="not an lvspc"):
        load_tree(tmp_path / "foreign", "rerun")


def test_sha256_and_containment(tmp_path: Path) -> None:
    import hashlib

    (tmp_path / "f").write_bytes(b"abc" * 1_000_000)
    assert sha256_file(tmp_path / "f") == hashlib.sha256(b"abc" * 1_000_000).hexdigest()
    assert contained(tmp_path, "sub/f") == (tmp_path / "sub" / "f").resolve()
    for escape in ("../f", "/etc/passwd", "a/../../f"):
        with pytest.raises(ArtifactError, match="outside"):
            contained(tmp_path / "entry", escape)
