"""Training: metrics, end to end on the toy (it must actually learn), and `lvspc collect/train` on cartpole."""

from __future__ import annotations

import dataclasses
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from lvspc_core.config import PerceptionConfig, resolve_config
from lvspc_core.contracts.specs import ImageSpec
from lvspc_core.perception.data import Dataset, DatasetError, collect_dataset, iterate_frames, validation_trajectories
from lvspc_core.perception.ensemble import Architecture, load_ensemble
from lvspc_core.perception.training import Evaluation, choose_threads, metrics, train_ensemble
from lvspc_core.testing.toys import TOY_IMAGE, toy_model, toy_renderer_spec

CPU = torch.device("cpu")
# Small enough for seconds on a busy 2-core CPU, big enough that the dot's position is learnt.
TOY_CFG = PerceptionConfig(
    trajectories=120, steps=10, chunk_size=200, members=3, conv_channels=(8, 16, 16, 16), hidden=64,
    epochs=6, patience=2, batch_size=16, lr=3e-3, val_fraction=0.2, cpu_threads=1,
)


@pytest.fixture(scope="module")
def toy_trained(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    root = tmp_path_factory.mktemp("train")
    data = collect_dataset(toy_model(), toy_renderer_spec(), TOY_CFG, root / "data", 0, progress=False)
    return data, train_ensemble(data, toy_model(), TOY_IMAGE, TOY_CFG, root, 0, CPU, progress=False)


def test_metrics_against_hand_computed_values() -> None:
    target = np.zeros((4, 2))
    mean = np.array([[0.5, 0.0], [1.5, 0.0], [-2.5, 0.0], [0.0, 3.0]])
    var = np.ones((4, 2))
    out = metrics(Evaluation(mean, var, target, 0.0), ["a", "b"], pixel_size=0.5, image_width=10)
    assert out["val_rmse"]["a"] == pytest.approx(np.sqrt((0.25 + 2.25 + 6.25) / 4))
    assert out["val_rmse"]["b"] == pytest.approx(1.5)
    assert out["val_rmse_pixels"]["b"] == pytest.approx(3.0)
    assert out["val_rmse_percent_width"]["b"] == pytest.approx(30.0)
    assert out["calibration"]["within_1sigma"] == {"a": 0.5, "b": 0.75}
    assert out["calibration"]["within_2sigma"] == {"a": 0.75, "b": 0.75}
    nll_b = 0.5 * np.log(2 * np.pi) + 0.5 * 9 / 4
    assert out["val_nll_per_dim"]["b"] == pytest.approx(nll_b)
    assert "val_rmse_pixels" not in metrics(Evaluation(mean, var, target, 0.0), ["a", "b"], None, 10)


def test_training_learns_the_toy_and_reports_it(toy_trained: tuple[Path, Path]) -> None:
    data, checkpoint = toy_trained
    report = json.loads((checkpoint.parent / "perception.json").read_text())
    for key in ("val_rmse", "val_nll", "calibration", "train_time_s", "train_images_per_s", "epochs", "members"):
        assert key in report, key
    assert report["members"] == 3 and 1 <= report["epochs"] <= 6 and report["cpu_threads"] == 1
    # the per-epoch log holds the same history, line by line
    lines = [json.loads(line) for line in (checkpoint.parent / "training.jsonl").read_text().splitlines()]
    assert [{k: v for k, v in line.items() if k != "train_seconds"} for line in lines] == report["history"]
    assert all(b["train_seconds"] >= a["train_seconds"] > 0 for a, b in zip(lines, lines[1:]))
    # Independent check of the reported RMSE: predict the validation frames with the loaded ensemble.
    ds = Dataset(data)
    val = validation_trajectories(ds.trajectories, TOY_CFG.val_fraction, 0)
    ens = load_ensemble(checkpoint, toy_model(), TOY_IMAGE, CPU)
    preds, targets = [], []
    for images, labels in iterate_frames(ds, val, 256):
        preds.append(ens.predict(images.float() / 255.0)[0])
        targets.append(labels)
    pred, target = torch.cat(preds), torch.cat(targets)
    rmse = float(((pred - target) ** 2).mean().sqrt())
    assert rmse == pytest.approx(report["val_rmse"]["x"], rel=1e-4)
    # The dot spans 16 px over 4 world units; predicting the mean would give RMSE = std(x) ≈ 0.9.
    assert rmse < 0.35 * float(target.std())
    assert 0.3 < report["calibration"]["within_2sigma"]["x"] <= 1.0


def test_training_is_deterministic_given_the_seed(toy_trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, checkpoint = toy_trained
    cfg = TOY_CFG.model_copy(update={"epochs": 1})
    a = train_ensemble(data, toy_model(), TOY_IMAGE, cfg, tmp_path / "a", 5, CPU, progress=False)
    b = train_ensemble(data, toy_model(), TOY_IMAGE, cfg, tmp_path / "b", 5, CPU, progress=False)
    ea, eb = (load_ensemble(p, toy_model(), TOY_IMAGE, CPU) for p in (a, b))
    x = torch.rand(3, *TOY_IMAGE.shape, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(ea.predict(x), eb.predict(x), atol=0, rtol=0)


def test_grouped_backend_trains_too(toy_trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, _ = toy_trained
    cfg = TOY_CFG.model_copy(update={"epochs": 1, "train_backend": "grouped"})
    ckpt = train_ensemble(data, toy_model(), TOY_IMAGE, cfg, tmp_path, 0, CPU, progress=False)
    report = json.loads((tmp_path / "perception.json").read_text())
    assert report["backend"] == "grouped" and np.isfinite(report["val_nll"])
    assert load_ensemble(ckpt, toy_model(), TOY_IMAGE, CPU).members == 3


def test_training_on_another_models_data_is_refused(toy_trained: tuple[Path, Path], tmp_path: Path) -> None:
    data, _ = toy_trained
    other = dataclasses.replace(toy_model(), name="other")
    with pytest.raises(DatasetError, match="holds data of model 'toy_integrator', not 'other'"):
        train_ensemble(data, other, TOY_IMAGE, TOY_CFG, tmp_path, 0, CPU, progress=False)
    with pytest.raises(DatasetError, match="images"):
        train_ensemble(data, toy_model(), ImageSpec(32, 32), TOY_CFG, tmp_path, 0, CPU, progress=False)


def test_thread_choice() -> None:
    tiny = Architecture.build(resolve_config("smoke").perception, ImageSpec(64, 64), 3)
    assert choose_threads(tiny, 64, None) == 1
    assert choose_threads(tiny, 64, 3) == 3


@pytest.mark.skipif(importlib.util.find_spec("lvspc_cartpole") is None, reason="lvspc-cartpole not installed")
def test_cli_collect_then_train_smoke_on_cartpole(tmp_path: Path) -> None:
    from lvspc_core.cli import main

    data = tmp_path / "data"
    args = ["--model", "cartpole", "--env", "tether", "--preset", "smoke", "--seed", "1"]
    assert main(["collect", *args, "--out", str(data)]) == 0
    assert main(["train", *args, "--data", str(data), "--out", str(tmp_path / "p")]) == 0
    report = json.loads((tmp_path / "p" / "perception.json").read_text())
    assert set(report["val_rmse"]) == {"p_x_cart", "p_x_mass", "p_y_mass"} or len(report["val_rmse"]) == 3
    assert "val_rmse_percent_width" in report  # the cart-pole renderer states its pixel size
    assert Dataset(data).manifest["frames"] == 40 * 10
