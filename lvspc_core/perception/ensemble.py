"""The probabilistic CNN ensemble φ: image → (μʸ, σʸ²), in two interchangeable forms.

Each member is a probabilistic CNN (paper, "Network Architectures"): per image stream 4 conv layers (3×3,
stride 2, ReLU), a fully connected layer, and — with several streams (RGB + depth) — a merge layer; the
output layer gives the mean and a softplus standard deviation of y (isotropic per dimension), floored by
``min_std``. Members are trained on normalised targets; :class:`Ensemble` un-normalises so its outputs are in
world units.

Two forms of the same weights exist because neither is fastest everywhere (``docs/performance.md``, *CNN
ensemble*):

* :class:`Member` — one network; a Python loop over M of them is the simple training form;
* :class:`GroupedEnsemble` — all M members stacked into grouped convolutions (``groups=M``) and batched
  matrix products. It trains on M different mini-batches at once (:meth:`GroupedEnsemble.forward_members`)
  and runs one shared batch of images through every member in a handful of kernels
  (:meth:`GroupedEnsemble.forward_shared`), which is what the online loop needs once per control step.

:func:`stack_members` / :func:`unstack_members` convert exactly between the two; checkpoints store the
member form.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from lvspc_core.config import PerceptionConfig
from lvspc_core.contracts.safe_io import ArtifactError, load_tree, save_tree
from lvspc_core.contracts.specs import ImageSpec, SimpleModel

CHECKPOINT_FORMAT = "lvspc-ensemble"
CHECKPOINT_VERSION = 2  # 2: one safetensors file through safe_io (1 was a pickle-based torch.save)


class EnsembleMismatchError(ValueError):
    """A checkpoint was loaded for a model or image spec other than the one it was trained for."""


# --------------------------------------------------------------------------------------------- architecture


@dataclass(frozen=True)
class Architecture:
    """Everything needed to rebuild a member network (stored in checkpoints)."""

    streams: tuple[int, ...]
    height: int
    width: int
    conv_channels: tuple[int, ...]
    hidden: int
    stream_hidden: int
    merge_hidden: int
    outputs: int
    members: int
    min_std: float

    @classmethod
    def build(cls, cfg: PerceptionConfig, image_spec: ImageSpec, outputs: int) -> Architecture:
        return cls(
            streams=tuple(image_spec.streams),
            height=image_spec.height,
            width=image_spec.width,
            conv_channels=tuple(cfg.conv_channels),
            hidden=cfg.hidden,
            stream_hidden=cfg.stream_hidden,
            merge_hidden=cfg.merge_hidden,
            outputs=outputs,
            members=cfg.members,
            min_std=cfg.min_std,
        )

    @property
    def multi_stream(self) -> bool:
        return len(self.streams) > 1

    @property
    def stream_width(self) -> int:
        """Units of each stream's fully connected layer (``hidden`` for one stream, else ``stream_hidden``)."""
        return self.stream_hidden if self.multi_stream else self.hidden

    def conv_output(self) -> tuple[int, int]:
        """Spatial size after the conv stack (3×3, stride 2, padding 1 halves, rounding up)."""
        h, w = self.height, self.width
        for _ in self.conv_channels:
            h, w = (h - 1) // 2 + 1, (w - 1) // 2 + 1
        return h, w

    @property
    def flat_features(self) -> int:
        h, w = self.conv_output()
        return self.conv_channels[-1] * h * w

    def macs_per_image(self) -> int:
        """Multiply-accumulates of one member's forward pass on one image (sizes the CPU thread choice)."""
        total = 0
        for c_in in self.streams:
            h, w = self.height, self.width
            for c_out in self.conv_channels:
                h, w = (h - 1) // 2 + 1, (w - 1) // 2 + 1
                total += h * w * c_out * c_in * 9
                c_in = c_out
            total += self.flat_features * self.stream_width
        if self.multi_stream:
            total += self.stream_width * len(self.streams) * self.merge_hidden
        last = self.merge_hidden if self.multi_stream else self.stream_width
        return total + last * 2 * self.outputs

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["streams"] = list(self.streams)
        d["conv_channels"] = list(self.conv_channels)
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> Architecture:
        d = dict(d)
        d["streams"] = tuple(d["streams"])
        d["conv_channels"] = tuple(d["conv_channels"])
        return cls(**d)


#: Weights of one member's first fully connected layer beyond which training stops fitting in memory
#: (weights, gradients and Adam's two moments of 10 members: 2**27 weights are 21 GB in float32).
MAX_FIRST_LAYER_WEIGHTS = 2**27


def check_image_size(image_spec: ImageSpec, cfg: PerceptionConfig) -> None:
    """Refuse, in one line naming the fix, images too small for the conv stack or too large for memory.

    Each 3×3 stride-2 layer halves the image, so below 2^L pixels a side the last layers see only padding;
    the flattened conv output grows with H·W, and with it the first fully connected layer.
    """
    h, w, layers = image_spec.height, image_spec.width, len(cfg.conv_channels)
    if min(h, w) < 2**layers:
        raise ValueError(
            f"{h}x{w} images are too small for the perception CNN: its {layers} stride-2 convolutions need at "
            f"least {2**layers} pixels a side; render at 64x64 (the paper's size)"
        )
    arch = Architecture.build(cfg, image_spec, outputs=1)
    weights = arch.flat_features * arch.stream_width
    if weights > MAX_FIRST_LAYER_WEIGHTS:
        raise ValueError(
            f"{h}x{w} images give the perception CNN a first fully connected layer of {weights / 1e6:.0f} M weights "
            f"per member (at most {MAX_FIRST_LAYER_WEIGHTS / 1e6:.0f} M fit in training memory); render at 64x64 "
            "(the paper's size) or set a smaller perception.hidden"
        )


def split_output(raw: Tensor, min_std: float) -> tuple[Tensor, Tensor]:
    """Raw network output ``[..., 2m]`` → (mean, variance) ``[..., m]``; std = softplus + ``min_std``."""
    m = raw.shape[-1] // 2
    std = F.softplus(raw[..., m:]) + min_std
    return raw[..., :m], std * std


def gaussian_nll(mean: Tensor, var: Tensor, target: Tensor, beta: float = 0.0) -> Tensor:
    """Mean Gaussian negative log-likelihood per element, including the ½·log 2π constant.

    ``beta > 0`` is β-NLL (Seitzer et al., ICLR 2022): each element's NLL weighted by ``stop_grad(var)^β``.
    The plain NLL's gradient on the mean is scaled by 1/σ², so frames the network finds hard get a large σ
    and then almost no push on their mean; β = 0.5 evens that out, β = 1 gives the mean the MSE's gradient.
    """
    nll = 0.5 * (torch.log(2 * math.pi * var) + (target - mean) ** 2 / var)
    if beta:
        nll = nll * var.detach() ** beta
    return nll.mean()


def combine_gaussians(means: Tensor, variances: Tensor) -> tuple[Tensor, Tensor]:
    """Moment-match the uniform mixture of M Gaussians ``[M, ...]`` into one (mean of means; mean of
    variances plus the population variance of the means)."""
    mean = means.mean(0)
    var = variances.mean(0) + ((means - mean) ** 2).mean(0)
    return mean, var


# --------------------------------------------------------------------------------------------- member form


def conv_stack(in_channels: int, channels: Sequence[int]) -> nn.Sequential:
    """The member's convolutional trunk (3x3, stride 2, ReLU per layer); public so that baselines encode images
    with the same architecture as one ensemble member, as the paper compares them."""
    layers: list[nn.Module] = []
    for c in channels:
        layers += [nn.Conv2d(in_channels, c, 3, stride=2, padding=1), nn.ReLU()]
        in_channels = c
    return nn.Sequential(*layers)


class Member(nn.Module):
    """One probabilistic CNN; ``forward`` returns the raw ``[B, 2m]`` output (see :func:`split_output`)."""

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        self.convs = nn.ModuleList(conv_stack(c, arch.conv_channels) for c in arch.streams)
        self.stream_fc = nn.ModuleList(nn.Linear(arch.flat_features, arch.stream_width) for _ in arch.streams)
        self.merge = (
            nn.Linear(arch.stream_width * len(arch.streams), arch.merge_hidden) if arch.multi_stream else None
        )
        last = arch.merge_hidden if arch.multi_stream else arch.stream_width
        self.out = nn.Linear(last, 2 * arch.outputs)

    def forward(self, x: Tensor) -> Tensor:
        parts = torch.split(x, list(self.arch.streams), dim=1)
        feats = [
            F.relu(fc(conv(p).flatten(1))) for p, conv, fc in zip(parts, self.convs, self.stream_fc, strict=True)
        ]
        h = torch.cat(feats, dim=1) if self.merge is not None else feats[0]
        if self.merge is not None:
            h = F.relu(self.merge(h))
        return self.out(h)


def make_members(arch: Architecture, seed: int) -> list[Member]:
    """M freshly initialised members (PyTorch default init), reproducible from ``seed``."""
    gen_state = torch.random.get_rng_state()
    try:
        torch.manual_seed(seed)
        return [Member(arch) for _ in range(arch.members)]
    finally:
        torch.random.set_rng_state(gen_state)


# --------------------------------------------------------------------------------------------- grouped form


class GroupedEnsemble(nn.Module):
    """All M members as grouped convolutions and batched linear layers (same weights as M :class:`Member`).

    Conv weights are stacked along the output channels, ``[M·C_out, C_in, 3, 3]``, so the same tensor is a
    ``groups=M`` convolution over M per-member inputs *and* — for the first layer — a plain convolution of
    one shared input into all members' channels (no input copy). Linear weights are ``[M, out, in]``.
    """

    def __init__(self, arch: Architecture) -> None:
        super().__init__()
        self.arch = arch
        m = arch.members
        self.conv_w = nn.ParameterList()
        self.conv_b = nn.ParameterList()
        for c_in in arch.streams:
            for c_out in arch.conv_channels:
                self.conv_w.append(nn.Parameter(torch.empty(m * c_out, c_in, 3, 3)))
                self.conv_b.append(nn.Parameter(torch.empty(m * c_out)))
                c_in = c_out
        self.lin_w = nn.ParameterList()
        self.lin_b = nn.ParameterList()
        shapes = [(arch.stream_width, arch.flat_features)] * len(arch.streams)
        if arch.multi_stream:
            shapes.append((arch.merge_hidden, arch.stream_width * len(arch.streams)))
        last = arch.merge_hidden if arch.multi_stream else arch.stream_width
        shapes.append((2 * arch.outputs, last))
        for out_f, in_f in shapes:
            self.lin_w.append(nn.Parameter(torch.empty(m, out_f, in_f)))
            self.lin_b.append(nn.Parameter(torch.empty(m, out_f)))

    @property
    def members(self) -> int:
        return self.arch.members

    def _linear(self, i: int, h: Tensor) -> Tensor:
        # h [M, B, in] → [M, B, out]
        return torch.baddbmm(self.lin_b[i].unsqueeze(1), h, self.lin_w[i].transpose(1, 2))

    def _streams(self, parts: Sequence[Tensor], shared: bool) -> Tensor:
        m, layers = self.members, len(self.arch.conv_channels)
        feats = []
        for s, x in enumerate(parts):
            for j in range(layers):
                w, b = self.conv_w[s * layers + j], self.conv_b[s * layers + j]
                groups = 1 if (shared and j == 0) else m
                x = F.relu(F.conv2d(x, w, b, stride=2, padding=1, groups=groups))
            bsz = x.shape[0]
            h = x.reshape(bsz, m, -1).transpose(0, 1)  # [M, B, F], each member's own flatten order
            feats.append(F.relu(self._linear(s, h)))
        n = len(parts)
        h = torch.cat(feats, dim=2) if n > 1 else feats[0]
        if self.arch.multi_stream:
            h = F.relu(self._linear(n, h))
            return self._linear(n + 1, h)
        return self._linear(n, h)

    def forward_shared(self, x: Tensor) -> Tensor:
        """One batch ``[B, C, H, W]`` through every member → raw ``[M, B, 2m]``."""
        return self._streams(torch.split(x, list(self.arch.streams), dim=1), shared=True)

    def forward_members(self, x: Tensor) -> Tensor:
        """Member i's own batch ``x[i]`` of ``[M, B, C, H, W]`` → raw ``[M, B, 2m]`` (for training)."""
        m, bsz, _, h, w = x.shape
        parts = []
        for p in torch.split(x, list(self.arch.streams), dim=2):
            parts.append(p.transpose(0, 1).reshape(bsz, m * p.shape[2], h, w))
        return self._streams(parts, shared=False)


def stack_members(members: Sequence[Member]) -> GroupedEnsemble:
    """The grouped form holding exactly these members' weights."""
    arch = members[0].arch
    grouped = GroupedEnsemble(arch)
    layers = len(arch.conv_channels)
    with torch.no_grad():
        for s in range(len(arch.streams)):
            for j in range(layers):
                convs = [mem.convs[s][2 * j] for mem in members]
                grouped.conv_w[s * layers + j].copy_(torch.cat([c.weight for c in convs], 0))
                grouped.conv_b[s * layers + j].copy_(torch.cat([c.bias for c in convs], 0))
        for i, lin in enumerate(_linears(members)):
            grouped.lin_w[i].copy_(torch.stack([li.weight for li in lin]))
            grouped.lin_b[i].copy_(torch.stack([li.bias for li in lin]))
    return grouped.to(next(members[0].parameters()).device)


def unstack_members(grouped: GroupedEnsemble) -> list[Member]:
    """The M members held by a grouped ensemble (e.g. after training in the grouped form)."""
    arch = grouped.arch
    device = grouped.conv_w[0].device
    members = [Member(arch).to(device) for _ in range(arch.members)]
    layers = len(arch.conv_channels)
    with torch.no_grad():
        for s in range(len(arch.streams)):
            for j in range(layers):
                ws = grouped.conv_w[s * layers + j].chunk(arch.members, 0)
                bs = grouped.conv_b[s * layers + j].chunk(arch.members, 0)
                for mem, w, b in zip(members, ws, bs, strict=True):
                    mem.convs[s][2 * j].weight.copy_(w)
                    mem.convs[s][2 * j].bias.copy_(b)
        for i, lin in enumerate(_linears(members)):
            for k, li in enumerate(lin):
                li.weight.copy_(grouped.lin_w[i][k])
                li.bias.copy_(grouped.lin_b[i][k])
    return members


def _linears(members: Sequence[Member]) -> list[list[nn.Linear]]:
    """Linear layers in the grouped form's order: per-stream FCs, the merge layer (if any), the output."""
    order: list[list[nn.Linear]] = [[mem.stream_fc[s] for mem in members] for s in range(len(members[0].arch.streams))]
    if members[0].merge is not None:
        order.append([mem.merge for mem in members])  # type: ignore[misc]
    order.append([mem.out for mem in members])
    return order


# --------------------------------------------------------------------------------------------- the ensemble


@dataclass(frozen=True)
class Normaliser:
    """Affine map between world-unit labels and the standardised targets the members are trained on."""

    mean: np.ndarray  # [m]
    std: np.ndarray  # [m]

    def to_dict(self) -> dict[str, list[float]]:
        return {"mean": [float(v) for v in self.mean], "std": [float(v) for v in self.std]}

    @classmethod
    def from_dict(cls, d: Mapping[str, Sequence[float]]) -> Normaliser:
        return cls(np.asarray(d["mean"], dtype=np.float64), np.asarray(d["std"], dtype=np.float64))


#: Batches up to this size go through the grouped form, larger ones through the member loop: on CPU the
#: grouped form is ~2× faster for one image, while oneDNN's grouped convolutions lose to M plain ones on
#: big batches (docs/performance.md, *CNN ensemble*).
GROUPED_MAX_BATCH = 16


class Ensemble:
    """A trained ensemble ready for inference: images in ``[low, high]`` → (μʸ, σʸ²) in world units.

    Small batches (the online loop's one image per step) use the grouped form, large ones the member loop —
    whichever was faster (docs/performance.md) — always under ``torch.inference_mode``.
    """

    def __init__(
        self,
        members: Sequence[Member],
        normaliser: Normaliser,
        image_spec: ImageSpec,
        label_names: Sequence[str],
        device: torch.device,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        self.loop = [m.to(device).eval() for m in members]
        self.net = stack_members(self.loop).eval()
        self.image_spec = image_spec
        self.label_names = tuple(label_names)
        self.device = device
        self.metadata = dict(metadata or {})
        self._scale = torch.as_tensor(normaliser.std, dtype=torch.float32, device=device)
        self._offset = torch.as_tensor(normaliser.mean, dtype=torch.float32, device=device)
        self.normaliser = normaliser
        for module in (self.net, *self.loop):
            for p in module.parameters():
                p.requires_grad_(False)

    @property
    def members(self) -> int:
        return self.net.members

    def _prepare(self, images: Tensor | np.ndarray) -> Tensor:
        x = torch.as_tensor(images, device=self.device, dtype=torch.float32)
        if x.ndim != 4 or tuple(x.shape[1:]) != self.image_spec.shape:
            raise ValueError(f"images must be [B, {', '.join(map(str, self.image_spec.shape))}], got {tuple(x.shape)}")
        lo, hi = self.image_spec.low, self.image_spec.high
        return x if (lo, hi) == (0.0, 1.0) else (x - lo) / (hi - lo)

    def predict_members(self, images: Tensor | np.ndarray) -> tuple[Tensor, Tensor]:
        """Each member's Gaussian in world units: means ``[M, B, m]``, variances ``[M, B, m]``."""
        with torch.inference_mode():
            x = self._prepare(images)
            if x.shape[0] <= GROUPED_MAX_BATCH:
                raw = self.net.forward_shared(x)
            else:
                raw = torch.stack([m(x) for m in self.loop])
            mean, var = split_output(raw, self.net.arch.min_std)
            return mean * self._scale + self._offset, var * self._scale**2

    def predict(self, images: Tensor | np.ndarray) -> tuple[Tensor, Tensor]:
        """The moment-matched ensemble Gaussian: mean ``[B, m]``, variance ``[B, m]`` (world units)."""
        means, variances = self.predict_members(images)
        with torch.inference_mode():
            return combine_gaussians(means, variances)


# --------------------------------------------------------------------------------------------- checkpoints


def save_checkpoint(
    path: Path,
    members: Sequence[Member],
    normaliser: Normaliser,
    model: SimpleModel,
    image_spec: ImageSpec,
    label_names: Sequence[str],
    extra: Mapping[str, Any],
) -> Path:
    """Write a checkpoint atomically as a safetensors file (weights as tensors, everything else as JSON in its
    header, see :mod:`lvspc_core.contracts.safe_io`): loading one can never run code, wherever it came from."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "version": CHECKPOINT_VERSION,
        "architecture": members[0].arch.to_dict(),
        "members": [{k: v.detach().cpu() for k, v in m.state_dict().items()} for m in members],
        "normaliser": normaliser.to_dict(),
        "model": model.name,
        "state_names": list(model.state_names),
        "label_names": list(label_names),
        "image_spec": image_spec.to_dict(),
        **dict(extra),
    }
    return save_tree(Path(path), payload)


def read_checkpoint(path: Path) -> dict[str, Any]:
    """The checkpoint's contents; :class:`~lvspc_core.contracts.safe_io.ArtifactError` for anything that is not one."""
    remedy = "train a new one (`lvspc train`, or delete its cache entry and run again)"
    payload = load_tree(Path(path), remedy)
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        raise ArtifactError(f"{path} is not an lvspc ensemble checkpoint; {remedy}")
    if payload.get("version") != CHECKPOINT_VERSION:
        raise ArtifactError(f"{path} has checkpoint version {payload.get('version')}, this lvspc reads {CHECKPOINT_VERSION}; {remedy}")
    return payload


def _stored_architecture(path: Path, payload: Mapping[str, Any]) -> Architecture:
    """The checkpoint's architecture, once its members' stored tensors are shown to be exactly what it builds.

    The comparison builds one member on the ``meta`` device (shapes, no memory), so a header whose
    architecture would allocate gigabytes, or weights of the wrong shape or with a key missing, is refused
    before anything is allocated.
    """
    remedy = "train a new one (`lvspc train`, or delete its cache entry and run again)"
    try:
        arch = Architecture.from_dict(payload["architecture"])
        with torch.device("meta"):
            expected = {k: tuple(v.shape) for k, v in Member(arch).state_dict().items()}
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        raise ArtifactError(f"{path} holds an invalid architecture ({' '.join(str(exc).split())[:60]}); {remedy}") from None
    stored = payload.get("members")
    if not isinstance(stored, list) or len(stored) != arch.members:
        raise ArtifactError(f"{path} stores {len(stored) if isinstance(stored, list) else 'no'} members, its architecture {arch.members}; {remedy}")
    for i, state in enumerate(stored):
        if not isinstance(state, Mapping) or not all(isinstance(v, torch.Tensor) for v in state.values()):
            raise ArtifactError(f"{path}: member {i} is not a set of weights; {remedy}")
        shapes = {k: tuple(v.shape) for k, v in state.items()}
        if shapes != expected:
            wrong = sorted(set(shapes) ^ set(expected)) or sorted(k for k in shapes if shapes[k] != expected[k])
            raise ArtifactError(f"{path}: member {i}'s weights do not match its architecture (at {wrong[0]}); {remedy}")
    return arch


def load_ensemble(path: Path, model: SimpleModel, image_spec: ImageSpec, device: torch.device) -> Ensemble:
    """Load a checkpoint written by :func:`lvspc_core.perception.training.train_ensemble` for inference.

    Raises :class:`EnsembleMismatchError` naming the mismatch when the checkpoint was trained for another
    simple model (name or observation labels) or another image spec.
    """
    payload = read_checkpoint(path)
    labels = list(model.state_names[: model.observation_dim])
    if payload["model"] != model.name:
        raise EnsembleMismatchError(
            f"{path} was trained for simple model {payload['model']!r}, not {model.name!r}: train an ensemble "
            f"for {model.name!r} (`lvspc train --model {model.name} ...`) or pass the matching --model"
        )
    if payload["label_names"] != labels:
        raise EnsembleMismatchError(
            f"{path} predicts y = {payload['label_names']} but model {model.name!r} observes {labels}: the model "
            "changed since training; retrain the ensemble"
        )
    if payload["image_spec"] != image_spec.to_dict():
        raise EnsembleMismatchError(
            f"{path} was trained on images {payload['image_spec']} but the environment gives "
            f"{image_spec.to_dict()}: train with the renderer paired with this environment's camera"
        )
    arch = _stored_architecture(path, payload)
    members = [Member(arch) for _ in range(arch.members)]
    for mem, state in zip(members, payload["members"], strict=True):
        mem.load_state_dict(state)
    metadata = {k: payload[k] for k in ("dataset", "config", "training") if k in payload}
    return Ensemble(
        members, Normaliser.from_dict(payload["normaliser"]), image_spec, labels, device, metadata
    )
