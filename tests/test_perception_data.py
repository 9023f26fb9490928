"""Dataset collection, format, resume and streaming, on the toy integrator and its dot renderer."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import casadi
import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_core.config import PerceptionConfig
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.perception.data import (
    MANIFEST,
    Dataset,
    DatasetError,
    ShuffledBatches,
    collect_dataset,
    iterate_frames,
    label_statistics,
    plan_chunks,
    quantize,
    validation_trajectories,
    write_npz,
)
from lvspc_core.symbolic import SymbolicDynamics
from lvspc_core.testing.toys import TOY_IMAGE, toy_model, toy_renderer_spec

CFG = PerceptionConfig(trajectories=23, steps=6, chunk_size=30)  # 5 trajectories (30 frames) per chunk


@pytest.fixture(scope="module")
def toy_dataset(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return collect_dataset(toy_model(), toy_renderer_spec(), CFG, tmp_path_factory.mktemp("ds") / "d", 3, False)


@settings(max_examples=50, deadline=None)
@given(trajectories=st.integers(1, 200), steps=st.integers(1, 60), chunk=st.integers(1, 500))
def test_chunks_hold_every_trajectory_once(trajectories: int, steps: int, chunk: int) -> None:
    plans = plan_chunks(trajectories, steps, chunk)
    ids = [t for p in plans for t in range(p.first, p.first + p.count)]
    assert ids == list(range(trajectories))
    assert all(p.count >= 1 for p in plans)
    assert all(p.count * steps <= max(chunk, steps) for p in plans)


def test_manifest_records_provenance_and_counts(toy_dataset: Path) -> None:
    manifest = json.loads((toy_dataset / MANIFEST).read_text())
    assert manifest["complete"] is True
    assert manifest["model"]["name"] == "toy_integrator"
    assert manifest["renderer"] == {"name": "toy_dot", "model": "toy_integrator", "camera": "toy_cam"}
    assert manifest["image_spec"] == TOY_IMAGE.to_dict()
    assert manifest["seed"] == 3 and manifest["label_names"] == ["x"]
    assert "lvspc-core" in manifest["versions"]
    assert [c["trajectories"] for c in manifest["chunks"]] == [5, 5, 5, 5, 3]
    assert manifest["frames"] == 23 * 6 and manifest["dropped_frames"] == 0
    assert sorted(p.name for p in toy_dataset.iterdir()) == [f"chunk-{i:05d}.npz" for i in range(5)] + [MANIFEST]


def test_chunks_are_rollouts_of_the_model_with_labels_y(toy_dataset: Path) -> None:
    ds = Dataset(toy_dataset)
    model = toy_model()
    dyn = SymbolicDynamics.from_model(model)
    lo, hi = model.parameter_bounds
    seen = []
    for i in range(len(ds.chunk_files)):
        d = ds.read(i, ("images", "labels", "states", "actions", "rho", "trajectory", "step"))
        assert d["images"].dtype == np.uint8 and d["images"].shape[1:] == TOY_IMAGE.shape
        np.testing.assert_array_equal(d["labels"], d["states"][:, :1])
        assert np.all((d["rho"] >= lo - 1e-6) & (d["rho"] <= hi + 1e-6))
        same = d["trajectory"][1:] == d["trajectory"][:-1]
        np.testing.assert_array_equal(d["step"][1:][same], d["step"][:-1][same] + 1)
        pred = dyn(
            torch.from_numpy(d["states"][:-1]).double(),
            torch.from_numpy(d["actions"][:-1]).double(),
            torch.from_numpy(d["rho"][:-1]).double(),
        ).numpy()
        np.testing.assert_allclose(pred[same], d["states"][1:][same], rtol=1e-5, atol=1e-5)
        seen.append(d["trajectory"])
    assert np.array_equal(np.unique(np.concatenate(seen)), np.arange(23))
    # The dot is drawn where the label says: its brightest column tracks x (toy: [-2, 2] spans 16 columns).
    d = ds.read(0, ("images", "labels"))
    brightest = d["images"][:, 0].astype(float).sum(1).argmax(1)
    expected = (d["labels"][:, 0] + 2.0) / 4.0 * 16 - 0.5
    visible = np.abs(d["labels"][:, 0]) < 1.8
    assert np.median(np.abs(brightest - expected)[visible]) <= 1.0


def test_parameters_nominal_when_not_randomized(tmp_path: Path) -> None:
    cfg = CFG.model_copy(update={"trajectories": 4, "randomize_parameters": False})
    ds = Dataset(collect_dataset(toy_model(), toy_renderer_spec(), cfg, tmp_path / "d", 0, False))
    rho = ds.read(0, ("rho",))["rho"]
    np.testing.assert_allclose(rho, np.broadcast_to(toy_model().nominal_parameters, rho.shape), rtol=1e-6)


def test_resume_after_interruption_is_byte_identical(tmp_path: Path) -> None:
    full = collect_dataset(toy_model(), toy_renderer_spec(), CFG, tmp_path / "full", 3, False)
    part = collect_dataset(toy_model(), toy_renderer_spec(), CFG, tmp_path / "part", 3, False)
    # Simulate a kill: the last two chunks never got written, one of them half-way (a torn tmp file).
    (part / "chunk-00004.npz").unlink()
    (part / "chunk-00003.npz").rename(part / "chunk-00003.npz.tmp")
    (part / "chunk-00003.npz.tmp").write_bytes((part / "chunk-00003.npz.tmp").read_bytes()[:100])
    manifest = json.loads((part / MANIFEST).read_text())
    manifest["complete"] = False
    (part / MANIFEST).write_text(json.dumps(manifest))
    with pytest.raises(DatasetError, match="incomplete"):
        Dataset(part)
    before = (part / "chunk-00000.npz").stat().st_mtime_ns
    collect_dataset(toy_model(), toy_renderer_spec(), CFG, part, 3, False)
    assert (part / "chunk-00000.npz").stat().st_mtime_ns == before  # kept, not rewritten
    assert sorted(p.name for p in part.iterdir()) == sorted(p.name for p in full.iterdir())
    for f in full.iterdir():
        assert (part / f.name).read_bytes() == f.read_bytes(), f.name
    (part / "chunk-00001.npz").unlink()  # a chunk lost from a complete dataset is re-made too
    collect_dataset(toy_model(), toy_renderer_spec(), CFG, part, 3, False)
    assert (part / "chunk-00001.npz").read_bytes() == (full / "chunk-00001.npz").read_bytes()


def test_collecting_into_a_different_dataset_is_refused(toy_dataset: Path) -> None:
    with pytest.raises(DatasetError, match="differs in seed"):
        collect_dataset(toy_model(), toy_renderer_spec(), CFG, toy_dataset, 4, False)
    with pytest.raises(DatasetError, match="differs in collection"):
        collect_dataset(toy_model(), toy_renderer_spec(), CFG.model_copy(update={"steps": 7}), toy_dataset, 3, False)


def test_non_finite_states_are_dropped(tmp_path: Path) -> None:
    def exploding(z: casadi.SX, u: casadi.SX, rho: casadi.SX) -> casadi.SX:
        return casadi.vertcat(z[0] * 1e30, z[1])

    model = dataclasses.replace(toy_model(), name="exploding", dynamics=exploding)
    renderer = dataclasses.replace(toy_renderer_spec(), model="exploding")
    cfg = CFG.model_copy(update={"trajectories": 4})
    ds = Dataset(collect_dataset(model, renderer, cfg, tmp_path / "d", 0, False))
    d = ds.read(0, ("states", "step"))
    assert np.isfinite(d["states"]).all()
    # x·1e30 is a finite float32 at steps 0 and 1 and overflows float32 (3.4e38) from step 2 on.
    assert set(d["step"].tolist()) == {0, 1}
    assert ds.manifest["dropped_frames"] == 4 * 6 - len(d["step"])


def test_write_npz_is_deterministic_and_readable(tmp_path: Path) -> None:
    arrays = {"a": np.arange(12, dtype=np.float32).reshape(3, 4), "b": np.array([1, 2], dtype=np.int64)}
    write_npz(tmp_path / "x.npz", arrays)
    first = (tmp_path / "x.npz").read_bytes()
    write_npz(tmp_path / "x.npz", arrays)
    assert (tmp_path / "x.npz").read_bytes() == first
    with np.load(tmp_path / "x.npz", allow_pickle=False) as z:
        for k, v in arrays.items():
            np.testing.assert_array_equal(z[k], v)
    assert not list(tmp_path.glob("*.tmp"))


def test_quantize_round_trip_within_half_a_step() -> None:
    spec = ImageSpec(2, 3, low=-1.0, high=3.0)
    x = np.random.default_rng(0).uniform(-1.0, 3.0, size=(5, *spec.shape)).astype(np.float32)
    q = quantize(x, spec)
    assert q.dtype == np.uint8
    back = q.astype(np.float32) / 255.0 * 4.0 - 1.0
    assert np.abs(back - x).max() <= 0.5 * 4.0 / 255.0 + 1e-6


def test_split_is_trajectory_wise_and_seeded() -> None:
    a = validation_trajectories(100, 0.1, 0)
    assert a.sum() == 10 and np.array_equal(a, validation_trajectories(100, 0.1, 0))
    assert not np.array_equal(a, validation_trajectories(100, 0.1, 1))
    assert validation_trajectories(3, 0.9, 0).sum() == 2  # always keeps one trajectory to train on


def test_label_statistics_match_numpy(toy_dataset: Path) -> None:
    ds = Dataset(toy_dataset)
    select = ~validation_trajectories(ds.trajectories, 0.2, 0)
    mean, std, count = label_statistics(ds, select)
    y = np.concatenate([ds.read(i, ("labels", "trajectory"))["labels"][select[ds.read(i)["trajectory"]]]
                        for i in range(len(ds.chunk_files))])
    assert count == len(y)
    np.testing.assert_allclose(mean, y.mean(0), rtol=1e-6)
    np.testing.assert_allclose(std, y.std(0), rtol=1e-5)


def test_streamed_batches_give_each_member_every_training_frame_once(toy_dataset: Path) -> None:
    ds = Dataset(toy_dataset)
    val = validation_trajectories(ds.trajectories, 0.2, 0)
    batches = ShuffledBatches(ds, ~val, members=3, batch_size=16, buffer_chunks=2, seed=0)
    train_labels = np.sort(np.concatenate([lab.numpy() for _, lab in iterate_frames(ds, ~val, 64)])[:, 0])
    val_labels = np.concatenate([lab.numpy() for _, lab in iterate_frames(ds, val, 64)])[:, 0]
    for _ in range(2):  # two epochs, different orders
        images, labels = zip(*list(batches), strict=True)
        labels_m = torch.cat(labels, dim=1).numpy()[..., 0]  # [M, N]
        assert images[0].dtype == torch.uint8 and images[0].shape[2:] == TOY_IMAGE.shape
        for member in labels_m:
            np.testing.assert_array_equal(np.sort(member), train_labels)
        assert not np.array_equal(labels_m[0], labels_m[1])
        assert not np.isin(val_labels, labels_m[0]).any()
