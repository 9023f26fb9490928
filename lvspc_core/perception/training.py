"""Training the ensemble: Gaussian NLL, Adam, trajectory-wise validation split, early stopping, metrics.

All M members are optimised by one Adam over their joint parameters on the *sum* of their losses. Adam's
update is elementwise and the members share no parameters, so this is exactly M independent Adam runs, in
either form (:class:`~lvspc_core.perception.ensemble.Member` loop or
:class:`~lvspc_core.perception.ensemble.GroupedEnsemble`). Every member draws its own mini-batches.

``train_ensemble`` writes ``ensemble.safetensors`` and ``perception.json`` (validation metrics) into ``out``.
"""

from __future__ import annotations

import copy
import json
import math
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.config import PerceptionConfig
from lvspc_core.contracts.safe_io import append_file, atomic_write_bytes, sha256_file
from lvspc_core.contracts.specs import ImageSpec, SimpleModel
from lvspc_core.devices import intra_op_threads
from lvspc_core.perception.data import (
    MANIFEST,
    Dataset,
    ShuffledBatches,
    iterate_frames,
    label_statistics,
    validation_trajectories,
)
from lvspc_core.perception.ensemble import (
    Architecture,
    GroupedEnsemble,
    Member,
    Normaliser,
    combine_gaussians,
    gaussian_nll,
    make_members,
    save_checkpoint,
    split_output,
    stack_members,
    unstack_members,
)

CHECKPOINT = "ensemble.safetensors"
METRICS = "perception.json"
#: One JSON line per finished epoch, written as training goes: ``tail -f`` it, and it survives a killed run.
EPOCH_LOG = "training.jsonl"
EVAL_BATCH = 512


def resolve_backend(name: str, device: torch.device) -> str:
    """``auto`` → the member loop on CPU (faster there, docs/performance.md), grouped convolutions on GPU."""
    if name != "auto":
        return name
    return "loop" if device.type == "cpu" else "grouped"


#: Below this many multiply-accumulates per optimiser step (forward, all members), train on one CPU
#: thread: tiny convolutions spend more time synchronising threads than computing.
SINGLE_THREAD_MACS = 2e8


def choose_threads(arch: Architecture, batch_size: int, requested: int | None) -> int:
    """CPU threads for training: ``requested`` (``perception.cpu_threads``) if given; else 1 for tiny nets,
    else every core this process may use. It depends on the network and the configuration only, never on how
    busy the machine is: on cores shared with other work, set ``perception.cpu_threads`` (docs/perception.md).
    """
    if requested is not None:
        return requested
    if arch.macs_per_image() * batch_size * arch.members < SINGLE_THREAD_MACS:
        return 1
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)


class TrainingError(RuntimeError):
    """Training diverged (a non-finite or exploding loss); nothing was saved."""


#: A Gaussian NLL of labels normalised to unit variance beyond which training has exploded: a network that
#: predicts the label mean with unit σ scores ≈ 1.4, and every working run is well below that.
EXPLODED_NLL = 1e4


def _check_loss(value: float, what: str, epoch: int, cfg: PerceptionConfig, limit: float = EXPLODED_NLL) -> None:
    """Stop on a non-finite ``value``, or one above ``limit`` (one batch may spike: its limit is infinite)."""
    if not math.isfinite(value) or value > limit:
        raise TrainingError(
            f"training stopped: the {what} is {value:.4g} at epoch {epoch}{' (diverged)' if math.isfinite(value) else ''}; nothing was saved. Check "
            f"the data (`lvspc collect` again) or lower perception.lr (now {cfg.lr})"
        )


class Trainer:
    """One optimiser step on M per-member batches, in the loop or the grouped form."""

    def __init__(self, members: list[Member], backend: str, lr: float, nll_beta: float = 0.0) -> None:
        self.backend = backend
        self.members = members
        self.grouped: GroupedEnsemble | None = stack_members(members) if backend == "grouped" else None
        params = self.grouped.parameters() if self.grouped is not None else [p for m in members for p in m.parameters()]
        self.optimizer = torch.optim.Adam(params, lr=lr)
        self.nll_beta = nll_beta
        self.min_std = members[0].arch.min_std

    def step(self, images: torch.Tensor, targets: torch.Tensor) -> float:
        """``images [M, b, C, H, W]`` in [0, 1], ``targets [M, b, m]`` normalised → mean member loss."""
        self.optimizer.zero_grad(set_to_none=True)
        if self.grouped is not None:
            mean, var = split_output(self.grouped.forward_members(images), self.min_std)
            losses = [gaussian_nll(mean[i], var[i], targets[i], self.nll_beta) for i in range(len(self.members))]
        else:
            losses = [
                gaussian_nll(*split_output(mem(images[i]), self.min_std), targets[i], self.nll_beta)
                for i, mem in enumerate(self.members)
            ]
        total = torch.stack(losses).sum()
        total.backward()
        self.optimizer.step()
        return float(total.detach()) / len(self.members)

    def current_members(self) -> list[Member]:
        """The members with the current weights (unstacked from the grouped form when training grouped)."""
        if self.grouped is not None:
            return unstack_members(self.grouped)
        return self.members


def _to_unit(images: torch.Tensor, device: torch.device) -> torch.Tensor:
    return images.to(device=device, dtype=torch.float32, non_blocking=True).div_(255.0)


@dataclass
class Evaluation:
    """Ensemble predictions on the validation frames, world units."""

    mean: np.ndarray  # [N, m]
    var: np.ndarray  # [N, m]
    target: np.ndarray  # [N, m]
    member_nll: float  # mean NLL of the members, normalised units (early-stopping criterion)


def evaluate(
    members: Sequence[Member],
    dataset: Dataset,
    select: np.ndarray,
    normaliser: Normaliser,
    device: torch.device,
) -> Evaluation:
    """Run every member over the selected frames (batched loop: fastest for large batches on CPU)."""
    scale = torch.as_tensor(normaliser.std, dtype=torch.float32, device=device)
    offset = torch.as_tensor(normaliser.mean, dtype=torch.float32, device=device)
    means, variances, targets, nll_sum, count = [], [], [], 0.0, 0
    min_std = members[0].arch.min_std
    for mem in members:
        mem.eval()
    with torch.inference_mode():
        for images, labels in iterate_frames(dataset, select, EVAL_BATCH):
            x = _to_unit(images, device)
            y = labels.to(device)
            raw = torch.stack([mem(x) for mem in members])
            mu, var = split_output(raw, min_std)  # normalised
            yn = (y - offset) / scale
            nll_sum += float(gaussian_nll(mu, var, yn.expand_as(mu))) * y.numel()
            count += y.numel()
            m, v = combine_gaussians(mu * scale + offset, var * scale**2)
            means.append(m.cpu().numpy())
            variances.append(v.cpu().numpy())
            targets.append(labels.numpy())
    for mem in members:
        mem.train()
    if count == 0:
        raise ValueError("no validation frames: increase trajectories or val_fraction")
    return Evaluation(
        np.concatenate(means), np.concatenate(variances), np.concatenate(targets), nll_sum / count
    )


def metrics(ev: Evaluation, labels: Sequence[str], pixel_size: float | None, image_width: int) -> dict[str, Any]:
    """``perception.json`` metrics: RMSE, NLL and calibration per y dimension (world units)."""
    err = ev.mean - ev.target
    sigma = np.sqrt(ev.var)
    rmse = np.sqrt((err**2).mean(0))
    nll = 0.5 * (np.log(2 * math.pi * ev.var) + err**2 / ev.var).mean(0)
    z = np.abs(err) / sigma
    per = lambda a: {name: float(v) for name, v in zip(labels, a, strict=True)}  # noqa: E731
    out: dict[str, Any] = {
        "val_frames": int(len(err)),
        "val_rmse": per(rmse),
        "val_nll": float(nll.mean()),
        "val_nll_per_dim": per(nll),
        "val_mean_sigma": per(sigma.mean(0)),
        "calibration": {"within_1sigma": per((z <= 1).mean(0)), "within_2sigma": per((z <= 2).mean(0))},
        "calibration_ideal": {"within_1sigma": 0.6827, "within_2sigma": 0.9545},
    }
    if pixel_size:
        out["pixel_size"] = pixel_size
        out["val_rmse_pixels"] = per(rmse / pixel_size)
        out["val_rmse_percent_width"] = per(100 * rmse / (pixel_size * image_width))
    return out


def train_ensemble(
    dataset_dir: Path,
    model: SimpleModel,
    image_spec: ImageSpec,
    cfg: PerceptionConfig,
    out: Path,
    seed: int,
    device: torch.device,
    progress: bool = True,
) -> Path:
    """Train ``cfg.members`` probabilistic CNNs on a collected dataset; returns the checkpoint path.

    ``out`` is a directory: it receives ``ensemble.safetensors`` and ``perception.json``. Training runs at most
    ``cfg.epochs`` passes and stops after ``cfg.patience`` passes without a better validation NLL; the best
    weights are kept. A non-finite training or validation loss stops training with :class:`TrainingError`
    before anything is saved, so a poisoned run never leaves a checkpoint to be cached and reused.
    """
    dataset = Dataset(Path(dataset_dir))
    dataset.check_compatible(model, image_spec)
    arch = Architecture.build(cfg, image_spec, outputs=len(dataset.label_names))
    with intra_op_threads(choose_threads(arch, cfg.batch_size, cfg.cpu_threads) if device.type == "cpu" else None) as threads:
        return _train(dataset, model, image_spec, cfg, arch, Path(out), seed, device, progress, threads)


def _train(
    dataset: Dataset,
    model: SimpleModel,
    image_spec: ImageSpec,
    cfg: PerceptionConfig,
    arch: Architecture,
    out: Path,
    seed: int,
    device: torch.device,
    progress: bool,
    threads: int,
) -> Path:
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    labels = dataset.label_names
    val_mask = validation_trajectories(dataset.trajectories, cfg.val_fraction, seed)
    train_mask = ~val_mask
    mean, std, n_train = label_statistics(dataset, train_mask)
    normaliser = Normaliser(mean, std)
    members = [m.to(device) for m in make_members(arch, seed)]
    backend = resolve_backend(cfg.train_backend, device)
    trainer = Trainer(members, backend, cfg.lr, cfg.nll_beta)
    batches = ShuffledBatches(dataset, train_mask, arch.members, cfg.batch_size, cfg.shuffle_buffer_chunks, seed)
    scale = torch.as_tensor(std, dtype=torch.float32, device=device)
    offset = torch.as_tensor(mean, dtype=torch.float32, device=device)

    best_nll, best_epoch, best_state = math.inf, 0, [copy.deepcopy(m.state_dict()) for m in members]
    history: list[dict[str, float]] = []
    train_seconds, trained_images = 0.0, 0
    bar = _bar(progress, total=cfg.epochs * n_train, desc=f"train {arch.members} members ({backend})")
    epoch_log = out / EPOCH_LOG
    atomic_write_bytes(epoch_log, b"")
    for epoch in range(1, cfg.epochs + 1):
        tick = time.perf_counter()
        losses = []
        for images, targets in batches:
            x = _to_unit(images, device)
            y = (targets.to(device) - offset) / scale
            losses.append(trainer.step(x, y))
            _check_loss(losses[-1], f"training loss of batch {len(losses)}", epoch, cfg, limit=math.inf)
            trained_images += x.shape[0] * x.shape[1]
            bar.update(x.shape[1])
            if len(losses) % 20 == 0:
                bar.set_postfix(loss=f"{np.mean(losses[-20:]):.3f}", epoch=epoch)
        train_seconds += time.perf_counter() - tick
        current = trainer.current_members()
        ev = evaluate(current, dataset, val_mask, normaliser, device)
        _check_loss(ev.member_nll, "validation NLL", epoch, cfg)
        history.append({"epoch": epoch, "train_nll": float(np.mean(losses)), "val_member_nll": ev.member_nll})
        with append_file(epoch_log) as log:
            log.write(json.dumps({**history[-1], "train_seconds": train_seconds}) + "\n")
        if ev.member_nll < best_nll:
            best_nll, best_epoch = ev.member_nll, epoch
            best_state = [copy.deepcopy(m.state_dict()) for m in current]
        elif epoch - best_epoch >= cfg.patience:
            break
    bar.close()

    for mem, state in zip(members, best_state, strict=True):
        mem.load_state_dict(state)
    final = evaluate(members, dataset, val_mask, normaliser, device)
    pixel_size = dataset.manifest.get("pixel_size")
    _check_loss(final.member_nll, "validation NLL of the best weights", best_epoch, cfg)
    report = metrics(final, labels, pixel_size, image_spec.width)
    if not math.isfinite(report["val_nll"]):  # in world units: labels too large for float32 overflow here
        raise TrainingError(f"training stopped: the validation NLL in world units is {report['val_nll']}; nothing was saved. Check the data (`lvspc collect` again)")
    report.update(
        {
            "members": arch.members,
            "backend": backend,
            "device": str(device),
            "cpu_threads": threads if device.type == "cpu" else None,
            "epochs": len(history),
            "best_epoch": best_epoch,
            "history": history,
            "train_frames": n_train,
            "train_time_s": train_seconds,
            "total_time_s": time.perf_counter() - started,
            "train_images_per_s": trained_images / max(train_seconds, 1e-9),
            "parameters_per_member": sum(p.numel() for p in members[0].parameters()),
            "dataset": str(dataset.path),
            "dataset_manifest_sha256": sha256_file(dataset.path / MANIFEST),
            "checkpoint": CHECKPOINT,
            "seed": seed,
        }
    )
    checkpoint = save_checkpoint(
        out / CHECKPOINT,
        members,
        normaliser,
        model,
        image_spec,
        labels,
        {
            "dataset": {
                "path": str(dataset.path),
                "manifest_sha256": report["dataset_manifest_sha256"],
                "seed": dataset.manifest["seed"],
                "frames": dataset.manifest["frames"],
                "renderer": dataset.manifest["renderer"],
            },
            "config": cfg.model_dump(mode="json"),
            "training": {k: report[k] for k in ("seed", "backend", "epochs", "best_epoch", "val_rmse", "val_nll")},
        },
    )
    atomic_write_bytes(out / METRICS, (json.dumps(report, indent=2) + "\n").encode())
    return checkpoint


def _bar(enabled: bool, **kwargs: Any) -> Any:
    from tqdm.auto import tqdm

    return tqdm(disable=not enabled, unit="img", **kwargs)
