"""A batched torch rasteriser of the cart-pole, seen by the tether env's front camera.

The CNN ensemble is trained on 100,000 renders (paper, Sec. V-D), so rendering must be cheap: every shape is
a signed distance field evaluated on the pixel-centre grid (cart box, pole capsule, mass disk, rail line,
distractors), turned into coverage by clamping ``0.5 − d / pixel`` to [0, 1] (exact area coverage for a
straight edge: one pixel of anti-aliasing), and composited in painter's order with ``lerp``. All frames of a
chunk are drawn at once with broadcasting, in float32 on the CPU; no OpenGL context, no per-frame Python.

Domain randomization (paper, Sec. III-B and Fig. 3a: "dimensions and parameters of the system") is the
appearance, sampled separately from the state so that ``render(states, appearance)`` is a pure function:
cart size, pole length (carried by the state), thickness and bend, mass size, every intensity, a background level
with a gentle gradient, pixel noise, and 0–2 distractor disks or boxes that are not part of y, so that the
target drawn by the tether env does not look like anything the CNN must track. Noise comes from a fixed
bank of Gaussian tiles addressed by per-frame indices and shifts in the appearance: the same frame always
gets the same noise, whatever batch it is rendered in.

The pole is drawn bent in a share of the frames (``pole_bend``: the sideways offset of its midpoint, as a
fraction of the cart–mass distance, on a parabola through both ends; 0 = the straight pole), while y stays
the cart and mass positions. Why: the env's tether is slack in ~20 % of closed-loop steps, where an
ensemble trained on straight poles only missed the mass by 14 cm (median; 2.6 cm when taut) and its
controller reached 0.68 of the test tasks, against 0.85 when fed the true positions with 3 cm of noise.
Trained for 24 epochs with bent poles, the slack error fell to 6 cm and the controller reached 0.90
(docs/results/tether.md, *Perception on a slack tether*). A slack tether of length L over a chord c sags by
about √(3c(L − c)/8): 0.2–0.3 of the chord at 90–80 % extension, the range drawn here.

Appearance keys (arrays, first axis = frame; lengths in metres, intensities in [0, 1]):

``background``, ``gradient_x``, ``gradient_y`` (per metre), ``rail_intensity``, ``rail_half_width``,
``cart_half_width``, ``cart_half_height``, ``cart_intensity``, ``pole_radius``, ``pole_bend``, ``pole_intensity``,
``mass_radius``, ``mass_intensity``, ``distractor_visible`` ``[B, K]`` (0/1), ``distractor_front`` ``[B, K]``
(0/1: drawn over the cart-pole), ``distractor_x``, ``distractor_y``, ``distractor_half_width``,
``distractor_half_height``, ``distractor_corner`` (corner radius; a disk is a box whose corner radius is its
half-size), ``distractor_intensity`` ``[B, K]``, ``noise_std``, ``noise_tile`` (int), ``noise_shift`` ``[B, 2]``
(int rows, cols).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import torch

from lvspc_core.contracts.specs import ImageSpec

from lvspc_cartpole.camera import FRONT_VIEW, FrontView
from lvspc_cartpole.dynamics import RAIL_Y

FLOAT_KEYS: tuple[str, ...] = (
    "background",
    "gradient_x",
    "gradient_y",
    "rail_intensity",
    "rail_half_width",
    "cart_half_width",
    "cart_half_height",
    "cart_intensity",
    "pole_radius",
    "pole_bend",
    "pole_intensity",
    "mass_radius",
    "mass_intensity",
    "noise_std",
)
DISTRACTOR_KEYS: tuple[str, ...] = (
    "distractor_visible",
    "distractor_front",
    "distractor_x",
    "distractor_y",
    "distractor_half_width",
    "distractor_half_height",
    "distractor_corner",
    "distractor_intensity",
)
INT_KEYS: tuple[str, ...] = ("noise_tile", "noise_shift")
#: Straight segments of the drawn pole (a bent pole is a polyline through points of its parabola).
POLE_SEGMENTS = 4
APPEARANCE_KEYS: tuple[str, ...] = FLOAT_KEYS + DISTRACTOR_KEYS + INT_KEYS


@dataclass(frozen=True)
class AppearanceRanges:
    """Uniform ranges of the domain randomization (metres, intensities in [0, 1]).

    Centred on what the tether env draws (background ~0.1–0.2, light rail and cart, a ~1.5 px tether, a
    bright 0.08 m mass, a medium-gray 0.1–0.15 m target) and wide around it, so that a tethered mass looks
    like *some* cart-pole. What y needs stays visible: the mass is brighter than the background and wider
    than the pole, and the cart is taller than the rail is thick.
    """

    background: tuple[float, float] = (0.0, 0.3)
    gradient: tuple[float, float] = (-0.03, 0.03)
    rail_intensity: tuple[float, float] = (0.3, 0.9)
    rail_half_width: tuple[float, float] = (0.0125, 0.0375)
    cart_half_width: tuple[float, float] = (0.05, 0.2)
    cart_half_height: tuple[float, float] = (0.04, 0.12)
    cart_intensity: tuple[float, float] = (0.4, 1.0)
    pole_radius: tuple[float, float] = (0.019, 0.075)
    #: the pole is at most this fraction of the mass radius, so the mass always bulges out at the pole's end
    pole_to_mass_radius: float = 0.75
    pole_intensity: tuple[float, float] = (0.35, 1.0)
    #: share of frames whose pole is drawn bent, and the |bend| range (midpoint offset / cart–mass distance)
    pole_bend_probability: float = 0.3
    pole_bend: tuple[float, float] = (0.05, 0.35)
    mass_radius: tuple[float, float] = (0.05, 0.14)
    mass_intensity: tuple[float, float] = (0.6, 1.0)
    max_distractors: int = 2
    distractor_disk_probability: float = 0.6
    distractor_front_probability: float = 0.3
    distractor_radius: tuple[float, float] = (0.05, 0.2)
    distractor_half_size: tuple[float, float] = (0.05, 0.25)
    distractor_intensity: tuple[float, float] = (0.2, 0.8)
    noise_std: tuple[float, float] = (0.0, 0.05)


class CartPoleRenderer:
    """Renders cart-pole states ``z [B, ≥3]`` (only y = z[:, :3] matters) as ``float32 [B, 1, H, W]``."""

    def __init__(
        self,
        view: FrontView = FRONT_VIEW,
        ranges: AppearanceRanges = AppearanceRanges(),
        chunk_size: int = 256,
        noise_tiles: int = 256,
        noise_seed: int = 20210301,
        threads: int | None = 1,
    ) -> None:
        """``threads``: torch intra-op threads while rendering (restored afterwards; None leaves torch's
        setting). One by default: each op here is ~1M floats, where a second OpenMP thread gains little
        (docs/performance.md, *Cart-pole renderer*) and, on cores shared with other work, spends its time
        waiting. Parallelise across processes instead."""
        self.threads = threads
        self.view = view
        self.ranges = ranges
        self.image_spec: ImageSpec = view.image_spec
        self.chunk_size = chunk_size
        # Pixel-centre coordinates, shaped to broadcast over [B, H, W].
        self._cols = torch.as_tensor(view.column_centres(), dtype=torch.float32).view(1, 1, -1)
        self._rows = torch.as_tensor(view.row_centres(), dtype=torch.float32).view(1, -1, 1)
        self._inv_pixel = 1.0 / view.pixel_size
        h, w = view.height, view.width
        generator = torch.Generator().manual_seed(noise_seed)
        self._noise = torch.randn(noise_tiles * h * w, generator=generator, dtype=torch.float32)
        self._noise_tiles = noise_tiles
        self._row_index = torch.arange(h).view(1, h, 1)
        self._col_index = torch.arange(w).view(1, 1, w)

    # ----------------------------------------------------------------------------------------- appearance
    def sample_appearance(self, rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
        """``count`` independent appearances (see the module docstring for the keys)."""
        r, v = self.ranges, self.view
        k = r.max_distractors

        def uniform(bounds: tuple[float, float], shape: int | tuple[int, ...] = count) -> np.ndarray:
            return rng.uniform(bounds[0], bounds[1], shape).astype(np.float32)

        mass_radius = uniform(r.mass_radius)
        bent = rng.random(count) < r.pole_bend_probability
        bend = np.where(bent, uniform(r.pole_bend) * rng.choice([-1.0, 1.0], count), 0.0)
        pole_upper = np.maximum(np.minimum(r.pole_radius[1], r.pole_to_mass_radius * mass_radius), r.pole_radius[0])
        pole_radius = r.pole_radius[0] + rng.random(count) * (pole_upper - r.pole_radius[0])
        out: dict[str, np.ndarray] = {
            "background": uniform(r.background),
            "gradient_x": uniform(r.gradient),
            "gradient_y": uniform(r.gradient),
            "rail_intensity": uniform(r.rail_intensity),
            "rail_half_width": uniform(r.rail_half_width),
            "cart_half_width": uniform(r.cart_half_width),
            "cart_half_height": uniform(r.cart_half_height),
            "cart_intensity": uniform(r.cart_intensity),
            "pole_radius": pole_radius.astype(np.float32),
            "pole_bend": bend.astype(np.float32),
            "pole_intensity": uniform(r.pole_intensity),
            "mass_radius": mass_radius,
            "mass_intensity": uniform(r.mass_intensity),
            "noise_std": uniform(r.noise_std),
        }
        number = rng.integers(0, k + 1, count)
        out["distractor_visible"] = (np.arange(k)[None, :] < number[:, None]).astype(np.float32)
        out["distractor_front"] = (rng.random((count, k)) < r.distractor_front_probability).astype(np.float32)
        out["distractor_x"] = uniform((v.x_min, v.x_max), (count, k))
        out["distractor_y"] = uniform((v.y_min, v.y_max), (count, k))
        disk = rng.random((count, k)) < r.distractor_disk_probability
        radius = uniform(r.distractor_radius, (count, k))
        half_w = np.where(disk, radius, uniform(r.distractor_half_size, (count, k)))
        half_h = np.where(disk, radius, uniform(r.distractor_half_size, (count, k)))
        corner = np.where(disk, radius, uniform((0.0, 0.3), (count, k)) * np.minimum(half_w, half_h))
        out["distractor_half_width"] = half_w.astype(np.float32)
        out["distractor_half_height"] = half_h.astype(np.float32)
        out["distractor_corner"] = corner.astype(np.float32)
        out["distractor_intensity"] = uniform(r.distractor_intensity, (count, k))
        out["noise_tile"] = rng.integers(0, self._noise_tiles, count).astype(np.int64)
        out["noise_shift"] = np.stack(
            [rng.integers(0, v.height, count), rng.integers(0, v.width, count)], axis=1
        ).astype(np.int64)
        return out

    # ----------------------------------------------------------------------------------------- render
    def render(self, states: np.ndarray, appearance: Mapping[str, np.ndarray]) -> np.ndarray:
        """Images ``float32 [B, 1, H, W]`` in [0, 1] of ``states [B, n]`` under appearance rows ``[B, ...]``."""
        states = np.asarray(states)
        if states.ndim != 2 or states.shape[1] < 3:
            raise ValueError(f"states must be [B, n >= 3] cart-pole states, got shape {states.shape}")
        count = states.shape[0]
        missing = [key for key in APPEARANCE_KEYS if key not in appearance]
        if missing:
            raise ValueError(f"appearance lacks {missing}; draw it with sample_appearance")
        for key in APPEARANCE_KEYS:
            if len(appearance[key]) != count:
                raise ValueError(f"appearance[{key!r}] has {len(appearance[key])} rows for {count} states")
        y = torch.as_tensor(states[:, :3], dtype=torch.float32)
        look = {
            key: torch.as_tensor(np.asarray(appearance[key]), dtype=torch.int64 if key in INT_KEYS else torch.float32)
            for key in APPEARANCE_KEYS
        }
        out = torch.empty((count, 1, self.view.height, self.view.width), dtype=torch.float32)
        previous = torch.get_num_threads()
        if self.threads is not None:
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                for start in range(0, count, self.chunk_size):
                    rows = slice(start, min(start + self.chunk_size, count))
                    out[rows, 0] = self._render_chunk(y[rows], {key: t[rows] for key, t in look.items()})
        finally:
            torch.set_num_threads(previous)
        return out.numpy()

    def _coverage(self, distance: torch.Tensor) -> torch.Tensor:
        """Signed distance (m) → covered fraction of a pixel, in place: 1 inside, 0 outside, 1 px ramp."""
        return distance.mul_(-self._inv_pixel).add_(0.5).clamp_(0.0, 1.0)

    def _area_preserving_radius(self, radius: torch.Tensor) -> torch.Tensor:
        """The one-pixel coverage ramp adds π·pixel²/12 to a disk's drawn area (8% for a 1 px radius, the
        size of the tether's mass); drawing radius √(R² − pixel²/12) instead keeps the area πR².
        Non-positive radii (nothing drawn) pass through."""
        pixel = self.view.pixel_size
        shrunk = torch.sqrt(torch.clamp(radius * radius - pixel * pixel / 12.0, min=0.0))
        return torch.where(radius > 0, shrunk, radius)

    def _segment_distance(
        self, start: tuple[torch.Tensor, torch.Tensor], end: tuple[torch.Tensor, torch.Tensor]
    ) -> torch.Tensor:
        """Distance ``[B, H, W]`` of every pixel centre to the segment ``start → end`` (ends per frame, ``[B, 1, 1]``)."""
        bx, by = end[0] - start[0], end[1] - start[1]
        inv_len2 = 1.0 / (bx * bx + by * by + 1e-12)
        px = self._cols - start[0]
        py = self._rows - start[1]
        h = (px * (bx * inv_len2) + py * (by * inv_len2)).clamp_(0.0, 1.0)
        return torch.hypot(torch.addcmul(px, h, bx, value=-1.0), torch.addcmul(py, h, by, value=-1.0))

    def _render_chunk(self, y: torch.Tensor, a: Mapping[str, torch.Tensor]) -> torch.Tensor:
        b = y.shape[0]
        xs, ys = self._cols, self._rows

        def per_frame(t: torch.Tensor) -> torch.Tensor:
            return t.view(b, 1, 1)

        img = (per_frame(a["background"]) + per_frame(a["gradient_x"]) * xs) + per_frame(a["gradient_y"]) * ys

        # Distractors [B, K, H, W]: rounded boxes (disks when the corner radius is the half-size).
        def distractor_field(t: torch.Tensor) -> torch.Tensor:
            return t.view(b, -1, 1, 1)

        corner = distractor_field(a["distractor_corner"])
        qx = (xs.unsqueeze(1) - distractor_field(a["distractor_x"])).abs_() - distractor_field(
            a["distractor_half_width"]
        ) + corner
        qy = (ys.unsqueeze(1) - distractor_field(a["distractor_y"])).abs_() - distractor_field(
            a["distractor_half_height"]
        ) + corner
        d = torch.hypot(qx.clamp(min=0.0), qy.clamp(min=0.0))
        d.add_(torch.maximum(qx, qy).clamp_(max=0.0)).sub_(corner)
        distractor_alpha = self._coverage(d).mul_(distractor_field(a["distractor_visible"]))
        front = distractor_field(a["distractor_front"])
        distractor_level = distractor_field(a["distractor_intensity"])
        k = distractor_alpha.shape[1]
        for i in range(k):
            img.lerp_(distractor_level[:, i], distractor_alpha[:, i] * (1.0 - front[:, i]))

        # Rail: a horizontal line at RAIL_Y across the whole view (depends on the row only).
        rail = self._coverage((ys - RAIL_Y).abs() - per_frame(a["rail_half_width"]))
        img.lerp_(per_frame(a["rail_intensity"]), rail.expand_as(img))

        # Pole: from the cart's centre to the mass, capsules along the parabola P(s) = pivot + s·c +
        # 4s(1 − s)·bend·c⊥ (c the pivot-to-mass vector, c⊥ it turned by +90°); straight when bend = 0.
        x_cart = per_frame(y[:, 0])
        cx = per_frame(y[:, 1]) - x_cart
        cy = per_frame(y[:, 2]) - RAIL_Y
        bend = per_frame(a["pole_bend"])

        def pole_point(s: float) -> tuple[torch.Tensor, torch.Tensor]:
            lift = 4.0 * s * (1.0 - s) * bend
            return x_cart + s * cx - lift * cy, RAIL_Y + s * cy + lift * cx

        d = None
        start = pole_point(0.0)
        for i in range(1, POLE_SEGMENTS + 1):
            end = pole_point(i / POLE_SEGMENTS)
            segment = self._segment_distance(start, end)
            d = segment if d is None else torch.minimum(d, segment)
            start = end
        img.lerp_(per_frame(a["pole_intensity"]), self._coverage(d.sub_(per_frame(a["pole_radius"]))))

        # Cart: a box centred on the rail.
        d = torch.maximum(
            (xs - x_cart).abs_() - per_frame(a["cart_half_width"]),
            (ys - RAIL_Y).abs() - per_frame(a["cart_half_height"]),
        )
        img.lerp_(per_frame(a["cart_intensity"]), self._coverage(d))

        # Mass: a disk at (p_x_mass, p_y_mass), its radius corrected so its drawn area is its true area.
        radius = self._area_preserving_radius(per_frame(a["mass_radius"]))
        d = torch.hypot(xs - per_frame(y[:, 1]), ys - per_frame(y[:, 2])).sub_(radius)
        img.lerp_(per_frame(a["mass_intensity"]), self._coverage(d))

        for i in range(k):
            img.lerp_(distractor_level[:, i], distractor_alpha[:, i] * front[:, i])

        # Pixel noise: a shifted tile of the fixed bank, so each frame's noise is fixed by its appearance.
        height, width = self.view.height, self.view.width
        shift = a["noise_shift"]
        row_part = (self._row_index + shift[:, 0].view(b, 1, 1)) % height * width + (
            a["noise_tile"].view(b, 1, 1) * (height * width)
        )
        col_part = (self._col_index + shift[:, 1].view(b, 1, 1)) % width
        noise = self._noise.take(row_part + col_part)
        img.addcmul_(noise, per_frame(a["noise_std"]))
        return img.clamp_(0.0, 1.0)
