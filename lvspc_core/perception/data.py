"""Offline simple-model data: collection with domain randomization, the on-disk format, streaming.

A dataset is a directory with ``manifest.json`` and compressed chunk files ``chunk-NNNNN.npz``
(``docs/dataset-format.md``). Chunk i holds whole trajectories and is a pure function of ``(seed, i)``: its
random numbers come from ``numpy.random.default_rng([seed, i])``, and it is written to a temporary file and
renamed, so a collection that is interrupted resumes at the first missing chunk and produces byte-identical
files (the zip entries carry a fixed timestamp for that reason).

Training streams the chunks (:class:`ShuffledBatches`): a few chunks at a time are decompressed into a
uint8 buffer and shuffled, never the whole set as float.
"""

from __future__ import annotations

import importlib.metadata as md
import io
import json
import math
import zipfile
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lvspc_core.config import PerceptionConfig
from lvspc_core.contracts.safe_io import atomic_write_bytes, contained
from lvspc_core.contracts.specs import ImageSpec, RendererSpec, SimpleModel
from lvspc_core.symbolic import SymbolicDynamics

DATASET_FORMAT = "lvspc-dataset"
DATASET_VERSION = 1
MANIFEST = "manifest.json"
#: Frames rendered per renderer call: bounds the float32 image memory of one call (128×128×4 → 16 MiB).
RENDER_BATCH = 256
_ZIP_TIME = (1980, 1, 1, 0, 0, 0)
#: Manifest entries that must agree for a resumed collection to continue an existing directory.
_IDENTITY_KEYS = ("format", "version", "model", "renderer", "image_spec", "seed", "collection", "chunks")


class DatasetError(ValueError):
    """A dataset directory is missing, incomplete, corrupt or belongs to another model/renderer/seed."""


@dataclass(frozen=True)
class ChunkPlan:
    """Chunk ``index`` holds trajectories ``first .. first + count - 1``."""

    index: int
    first: int
    count: int

    @property
    def filename(self) -> str:
        return f"chunk-{self.index:05d}.npz"


def plan_chunks(trajectories: int, steps: int, chunk_size: int) -> list[ChunkPlan]:
    """Whole trajectories per chunk, about ``chunk_size`` frames each (at least one trajectory)."""
    per_chunk = max(1, chunk_size // steps)
    return [
        ChunkPlan(i, first, min(per_chunk, trajectories - first))
        for i, first in enumerate(range(0, trajectories, per_chunk))
    ]


# --------------------------------------------------------------------------------------------- chunk files


def write_npz(path: Path, arrays: Mapping[str, np.ndarray]) -> None:
    """Compressed ``.npz`` written atomically (tmp + rename) with fixed zip timestamps: same data, same bytes."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=6) as zf:
        for name, arr in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_TIME)
            info.compress_type = zipfile.ZIP_DEFLATED
            with zf.open(info, "w", force_zip64=True) as fh:
                np.lib.format.write_array(fh, np.ascontiguousarray(arr), allow_pickle=False)
    atomic_write_bytes(path, buf.getvalue())


def _write_json(path: Path, data: Mapping[str, Any]) -> None:
    atomic_write_bytes(path, (json.dumps(data, indent=2, sort_keys=True) + "\n").encode())


def quantize(images: np.ndarray, spec: ImageSpec) -> np.ndarray:
    """float images in ``[low, high]`` → uint8 (1/255 of the range per step; 4× smaller than float32)."""
    scaled = (np.asarray(images, dtype=np.float32) - spec.low) / (spec.high - spec.low)
    return np.rint(np.clip(scaled, 0.0, 1.0) * 255.0).astype(np.uint8)


def make_chunk(
    model: SimpleModel,
    renderer: Any,
    image_spec: ImageSpec,
    plan: ChunkPlan,
    steps: int,
    seed: int,
    randomize_parameters: bool,
) -> dict[str, np.ndarray]:
    """Roll out, render and label the trajectories of one chunk, from ``default_rng([seed, index])`` alone.

    Frames are the states z_0 … z_{steps−1} of each rollout (z_0 from the model's sampler, then one random
    action per step; frame t stores the action applied *after* it, so z_{t+1} = f(z_t, u_t, ρ)). Non-finite
    states are dropped (with every later frame of their trajectory).
    """
    rng = np.random.default_rng([seed, plan.index])
    z0, actions = model.sample_rollout_inputs(rng, plan.count, steps)
    z0 = np.asarray(z0, dtype=np.float64).reshape(plan.count, model.state_dim)
    actions = np.asarray(actions, dtype=np.float64).reshape(plan.count, steps, model.control_dim)
    actions = np.clip(actions, model.control_lower, model.control_upper)
    lo, hi = model.parameter_bounds
    if randomize_parameters:
        rho = rng.uniform(lo, hi, size=(plan.count, model.parameter_dim))
    else:
        rho = np.broadcast_to(model.nominal_parameters, (plan.count, model.parameter_dim)).copy()
    dyn = SymbolicDynamics.from_model(model)
    with torch.no_grad():
        states = dyn.rollout(
            torch.from_numpy(z0), torch.from_numpy(actions[:, : steps - 1]), torch.from_numpy(rho)
        ).numpy()  # [count, steps, n]
    # Finite as stored (float32), and every earlier frame of the trajectory finite too.
    with np.errstate(over="ignore"):
        finite = np.logical_and.accumulate(np.isfinite(states.astype(np.float32)).all(-1), axis=1)
    traj = np.broadcast_to(np.arange(plan.first, plan.first + plan.count)[:, None], finite.shape)
    step = np.broadcast_to(np.arange(steps)[None, :], finite.shape)
    keep = finite.reshape(-1)
    flat_states = states.reshape(-1, model.state_dim)[keep]
    images = np.empty((len(flat_states), *image_spec.shape), dtype=np.uint8)
    for start in range(0, len(flat_states), RENDER_BATCH):
        batch = flat_states[start : start + RENDER_BATCH]
        appearance = renderer.sample_appearance(rng, len(batch))
        rendered = np.asarray(renderer.render(batch, appearance), dtype=np.float32)
        bad = _first_non_finite(rendered)
        if bad is not None:  # quantising would turn NaN into a plausible pixel value: refuse instead
            raise DatasetError(
                f"chunk {plan.index}: the renderer gave non-finite pixels for frame {start + bad} "
                f"(state {batch[bad].tolist()}); fix the renderer, nothing was written"
            )
        images[start : start + len(batch)] = quantize(rendered, image_spec)
    return {
        "images": images,
        "labels": flat_states[:, : model.observation_dim].astype(np.float32),
        "states": flat_states.astype(np.float32),
        "actions": actions.reshape(-1, model.control_dim)[keep].astype(np.float32),
        "rho": np.repeat(rho, steps, axis=0)[keep].astype(np.float32),
        "trajectory": traj.reshape(-1)[keep].astype(np.int64),
        "step": step.reshape(-1)[keep].astype(np.int32),
    }


def _first_non_finite(values: np.ndarray) -> int | None:
    """Index along axis 0 of the first entry holding a NaN or infinity (None: all finite, or not floats)."""
    if not np.issubdtype(values.dtype, np.inexact) or values.size == 0:
        return None
    bad = ~np.isfinite(values.reshape(len(values), -1)).all(axis=1)
    return int(np.argmax(bad)) if bad.any() else None


#: Samples of ``SimpleModel.sample_states`` that span the labels a model can produce, and the margin around
#: their range, in widths of it (at least one unit of the label): a finite but absurd label (1e12 m) is poison.
RANGE_SAMPLES = 4096
RANGE_MARGIN = 1.0


def observation_range(model: SimpleModel) -> tuple[np.ndarray, np.ndarray]:
    """The box y = z[:m] of every label of ``model`` must lie in: the range of the states the model declares
    it visits (``sample_states``), widened by :data:`RANGE_MARGIN` of its width on each side."""
    y = np.asarray(model.sample_states(np.random.default_rng(0), RANGE_SAMPLES), dtype=np.float64)[:, : model.observation_dim]
    lo, hi = y.min(0), y.max(0)
    margin = RANGE_MARGIN * np.maximum(hi - lo, 1.0)
    return lo - margin, hi + margin


def read_chunk(
    path: Path, keys: tuple[str, ...], label_range: tuple[np.ndarray, np.ndarray] | None = None, image_shape: tuple[int, ...] | None = None
) -> dict[str, np.ndarray]:
    """Arrays ``keys`` of one chunk file, validated where data enters training: images must be uint8 (of
    ``image_shape``) and labels finite (and inside ``label_range``), so a damaged or poisoned chunk is refused
    by name instead of being trained on."""
    try:
        with np.load(path, allow_pickle=False) as z:
            arrays = {k: z[k] for k in keys}
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise DatasetError(f"{path} is missing or corrupt ({exc}); delete it and re-run `lvspc collect`") from None
    if "images" in arrays and arrays["images"].dtype != np.uint8:
        raise DatasetError(f"{path}: images are {arrays['images'].dtype}, not uint8; delete it and re-run `lvspc collect`")
    if "images" in arrays and image_shape is not None and arrays["images"].shape[1:] != tuple(image_shape):
        raise DatasetError(f"{path}: images are {arrays['images'].shape[1:]}, not {tuple(image_shape)}; delete it and re-run `lvspc collect`")
    for key in ("labels", "states", "actions", "rho"):
        bad = _first_non_finite(arrays[key]) if key in arrays else None
        if bad is not None:
            raise DatasetError(
                f"{path}: {key} of frame {bad} are not finite ({arrays[key][bad].tolist()}); the chunk is damaged "
                "or poisoned: delete it and re-run `lvspc collect`"
            )
    if "labels" in arrays and label_range is not None and len(arrays["labels"]):
        outside = ~((arrays["labels"] >= label_range[0]) & (arrays["labels"] <= label_range[1]))
        if outside.any():
            frame, dim = (int(i) for i in np.argwhere(outside)[0])
            raise DatasetError(
                f"{path}: label {dim} of frame {frame} is {arrays['labels'][frame, dim]:.4g}, outside the model's range "
                f"{label_range[0][dim]:.4g}..{label_range[1][dim]:.4g}; the chunk is poisoned: delete it and re-run `lvspc collect`"
            )
    return arrays


# --------------------------------------------------------------------------------------------- collection


def plugin_versions() -> dict[str, str]:
    """Installed lvspc distributions (core and plugins) and their versions, for the manifest."""
    out: dict[str, str] = {}
    for dist in md.distributions():
        name = dist.metadata["Name"] or ""
        if name.lower().startswith("lvspc"):
            out[name] = dist.version
    return dict(sorted(out.items()))


def _manifest(
    model: SimpleModel, renderer_spec: RendererSpec, cfg: PerceptionConfig, seed: int, plans: list[ChunkPlan]
) -> dict[str, Any]:
    return {
        "format": DATASET_FORMAT,
        "version": DATASET_VERSION,
        "model": {
            "name": model.name,
            "state_names": list(model.state_names),
            "observation_dim": model.observation_dim,
            "parameter_names": [p.name for p in model.parameters],
            "dt": model.dt,
        },
        "renderer": {"name": renderer_spec.name, "model": renderer_spec.model, "camera": renderer_spec.camera},
        "image_spec": renderer_spec.image_spec.to_dict(),
        "label_names": list(model.state_names[: model.observation_dim]),
        "seed": seed,
        "collection": {
            "trajectories": cfg.trajectories,
            "steps": cfg.steps,
            "chunk_size": cfg.chunk_size,
            "randomize_parameters": cfg.randomize_parameters,
            "image_dtype": "uint8",
        },
        "chunks": [{"file": p.filename, "first_trajectory": p.first, "trajectories": p.count} for p in plans],
        "versions": plugin_versions(),
    }


def _identity(manifest: Mapping[str, Any], key: str) -> Any:
    """A manifest entry as planned (chunk frame counts are only known once a chunk is written)."""
    value = manifest.get(key)
    if key == "chunks" and isinstance(value, list):
        return [{k: v for k, v in c.items() if k != "frames"} for c in value]
    return value


def collect_dataset(
    model: SimpleModel,
    renderer_spec: RendererSpec,
    cfg: PerceptionConfig,
    out: Path,
    seed: int,
    progress: bool = True,
) -> Path:
    """Collect (or finish collecting) a dataset in directory ``out``; returns ``out``.

    Existing chunks of the same collection are kept, so re-running after an interruption only writes the
    missing ones. A directory holding a different collection (model, renderer, seed or sizes) is an error
    rather than silently mixed data.
    """
    if renderer_spec.model != model.name:
        raise DatasetError(f"renderer {renderer_spec.name!r} draws model {renderer_spec.model!r}, not {model.name!r}")
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plans = plan_chunks(cfg.trajectories, cfg.steps, cfg.chunk_size)
    manifest = _manifest(model, renderer_spec, cfg, seed, plans)
    path = out / MANIFEST
    if path.exists():
        try:
            old = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{path} is not valid JSON ({exc}); delete {out} and collect again") from None
        diff = [k for k in _IDENTITY_KEYS if _identity(old, k) != _identity(manifest, k)]
        if diff:
            raise DatasetError(
                f"{out} already holds a different dataset (differs in {', '.join(diff)}); "
                "choose another output directory or delete this one"
            )
        if old.get("complete") and all((out / p.filename).exists() for p in plans):
            return out
    for stale in out.glob("*.tmp"):  # torn writes of an interrupted run
        stale.unlink()
    manifest["complete"] = False
    _write_json(path, manifest)

    renderer = renderer_spec.factory()
    pixel_size = _pixel_size(renderer)
    missing = [p for p in plans if not (out / p.filename).exists()]
    bar = _progress(progress, total=sum(p.count for p in plans) * cfg.steps, initial=0, desc="collect")
    bar.update(sum(p.count for p in plans if p not in missing) * cfg.steps)
    for plan in missing:
        arrays = make_chunk(
            model, renderer, renderer_spec.image_spec, plan, cfg.steps, seed, cfg.randomize_parameters
        )
        write_npz(out / plan.filename, arrays)
        bar.update(plan.count * cfg.steps)
    bar.close()
    frames = []
    for plan, entry in zip(plans, manifest["chunks"], strict=True):
        frames.append(int(read_chunk(out / plan.filename, ("images", "labels", "trajectory"))["trajectory"].shape[0]))
        entry["frames"] = frames[-1]
    manifest["frames"] = int(sum(frames))
    manifest["dropped_frames"] = int(cfg.trajectories * cfg.steps - sum(frames))
    manifest["pixel_size"] = pixel_size
    manifest["complete"] = True
    _write_json(path, manifest)
    return out


def _pixel_size(renderer: Any) -> float | None:
    """World units per pixel, when the renderer says (``renderer.pixel_size`` or ``renderer.view.pixel_size``):
    lets training report errors in pixels and as a share of the image width."""
    for owner in (renderer, getattr(renderer, "view", None)):
        value = getattr(owner, "pixel_size", None)
        if isinstance(value, (int, float)) and math.isfinite(value) and value > 0:
            return float(value)
    return None


def _progress(enabled: bool, **kwargs: Any) -> Any:
    from tqdm.auto import tqdm

    return tqdm(disable=not enabled, unit="frame", **kwargs)


# --------------------------------------------------------------------------------------------- reading


class Dataset:
    """A complete dataset directory: its manifest and chunk-wise access (nothing loaded up front)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        mpath = self.path / MANIFEST
        if not mpath.exists():
            raise DatasetError(f"{self.path} is not a dataset: no {MANIFEST} (run `lvspc collect` first)")
        try:
            self.manifest: dict[str, Any] = json.loads(mpath.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise DatasetError(f"{mpath} is not valid JSON ({exc}); delete {self.path} and re-run `lvspc collect`") from None
        if self.manifest.get("format") != DATASET_FORMAT or self.manifest.get("version") != DATASET_VERSION:
            raise DatasetError(f"{self.path}: unknown dataset format {self.manifest.get('format')!r} "
                               f"version {self.manifest.get('version')!r}")
        if not self.manifest.get("complete"):
            raise DatasetError(f"{self.path}: collection is incomplete; re-run `lvspc collect` to resume it")
        self.image_spec = ImageSpec(
            height=self.manifest["image_spec"]["height"],
            width=self.manifest["image_spec"]["width"],
            streams=tuple(self.manifest["image_spec"]["streams"]),
            stream_names=tuple(self.manifest["image_spec"]["stream_names"]),
            low=self.manifest["image_spec"]["low"],
            high=self.manifest["image_spec"]["high"],
        )

    @property
    def chunk_files(self) -> list[Path]:
        return [contained(self.path, c["file"]) for c in self.manifest["chunks"]]

    @property
    def trajectories(self) -> int:
        return int(self.manifest["collection"]["trajectories"])

    @property
    def label_names(self) -> list[str]:
        return list(self.manifest["label_names"])

    def read(self, chunk: int, keys: tuple[str, ...] = ("images", "labels", "trajectory")) -> dict[str, np.ndarray]:
        """Arrays ``keys`` of one chunk (npz members are decompressed only when asked for), validated: once
        :meth:`check_compatible` has named the model, its labels must lie in the model's range too."""
        return read_chunk(self.chunk_files[chunk], keys, self.label_range, self.image_spec.shape)

    #: The box labels must lie in (:func:`observation_range`), set by :meth:`check_compatible`.
    label_range: tuple[np.ndarray, np.ndarray] | None = None

    def check_compatible(self, model: SimpleModel, image_spec: ImageSpec) -> None:
        """Raise :class:`DatasetError` unless this data was made for ``model`` at ``image_spec``; from then on
        every chunk read is checked against the model's label range."""
        if self.manifest["model"]["name"] != model.name:
            raise DatasetError(
                f"{self.path} holds data of model {self.manifest['model']['name']!r}, not {model.name!r}"
            )
        labels = list(model.state_names[: model.observation_dim])
        if self.label_names != labels:
            raise DatasetError(f"{self.path} labels {self.label_names} but model {model.name!r} observes {labels}")
        if self.image_spec != image_spec:
            raise DatasetError(
                f"{self.path} holds {self.image_spec.to_dict()} images, not {image_spec.to_dict()}: collect with the "
                "renderer paired with this environment"
            )
        self.label_range = observation_range(model)


def validation_trajectories(trajectories: int, fraction: float, seed: int) -> np.ndarray:
    """Boolean mask ``[trajectories]``: which trajectories are held out (a seeded, trajectory-wise split)."""
    count = min(trajectories - 1, max(1, math.ceil(fraction * trajectories)))
    mask = np.zeros(trajectories, dtype=bool)
    mask[np.random.default_rng([seed, 7]).permutation(trajectories)[:count]] = True
    return mask


def label_statistics(dataset: Dataset, select: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Mean, std (floored at 1e-6) and count of the labels of the selected trajectories, one chunk at a time."""
    total = None
    count = 0
    for i in range(len(dataset.chunk_files)):
        d = dataset.read(i, ("labels", "trajectory"))
        y = d["labels"][select[d["trajectory"]]].astype(np.float64)
        if total is None:
            total = np.zeros((2, y.shape[1]))
        total[0] += y.sum(0)
        total[1] += (y**2).sum(0)
        count += len(y)
    if total is None or count == 0:
        raise DatasetError(f"{dataset.path}: no training frames")
    mean = total[0] / count
    std = np.sqrt(np.maximum(total[1] / count - mean**2, 0.0))
    return mean, np.maximum(std, 1e-6), count


class ShuffledBatches:
    """Training batches for M members streamed from chunks: each member sees its own random order.

    Per pass, the chunks are visited in a random order, ``buffer_chunks`` at a time; the selected frames of
    those chunks (uint8) are held once and each member draws its own permutation of them. Yields
    ``(images uint8 [M, b, C, H, W], labels float32 [M, b, m])`` as torch tensors.
    """

    def __init__(
        self, dataset: Dataset, select: np.ndarray, members: int, batch_size: int, buffer_chunks: int, seed: int
    ) -> None:
        self.dataset = dataset
        self.select = select
        self.members = members
        self.batch_size = batch_size
        self.buffer_chunks = max(1, buffer_chunks)
        self.seed = seed
        self.epoch = 0

    def __iter__(self) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
        rng = np.random.default_rng([self.seed, 11, self.epoch])
        self.epoch += 1
        order = rng.permutation(len(self.dataset.chunk_files))
        for start in range(0, len(order), self.buffer_chunks):
            parts = [self.dataset.read(int(i)) for i in order[start : start + self.buffer_chunks]]
            keep = [self.select[p["trajectory"]] for p in parts]
            images = np.concatenate([p["images"][k] for p, k in zip(parts, keep, strict=True)])
            labels = np.concatenate([p["labels"][k] for p, k in zip(parts, keep, strict=True)])
            del parts
            n = len(labels)
            if n == 0:
                continue
            perms = np.stack([rng.permutation(n) for _ in range(self.members)])
            for b in range(0, n, self.batch_size):
                idx = perms[:, b : b + self.batch_size]
                yield torch.from_numpy(images[idx]), torch.from_numpy(labels[idx])


def iterate_frames(
    dataset: Dataset, select: np.ndarray, batch_size: int
) -> Iterator[tuple[torch.Tensor, torch.Tensor]]:
    """Selected frames in storage order, ``(images uint8 [b, C, H, W], labels [b, m])`` (for evaluation)."""
    for i in range(len(dataset.chunk_files)):
        d = dataset.read(i)
        keep = select[d["trajectory"]]
        images, labels = d["images"][keep], d["labels"][keep]
        for b in range(0, len(labels), batch_size):
            yield torch.from_numpy(images[b : b + batch_size]), torch.from_numpy(labels[b : b + batch_size])
