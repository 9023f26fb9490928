"""RGBD images of the rigid link from the rope task's overhead camera, under domain randomization.

A batched ray caster in torch: one ray per pixel centre of the same pinhole camera as the rope env (see
:mod:`lvspc_rigid_link.camera`), intersected analytically with the table plane, axis-aligned boxes (the
obstacles and their protrusions; slab test) and capsules (the link, and "arm" capsules over each end that
stand in for the KUKA wrists and forearms which hide the rope's ends in the env's images). The nearest hit
gives the colour, a Lambert shade and the metric depth along the optical axis, normalised over [near, far]
like the env's depth channel. Pixel-centre rays and no anti-aliasing, like PyBullet's TinyRenderer.

Randomized per image (paper Fig. 4b: the link's dimensions, the obstacles' number, dimensions and location):
the link radius, colour and sag; 1–3 blocks around the gap (the env's two blocks, jittered in size, position
and gap width, and an extra block anywhere), each inner face with a protrusion or not; the arm capsules (present
or not, their size, direction, colour); table colour; light direction, ambient and diffuse strength; the
camera pose (eye and target ±1 cm); pixel noise. Half of the images use colours near the env's own, half uniform
random colours, so the data covers the env without depending on its exact look. The obstacle numbers and
colours are the rope env's own (:mod:`lvspc_rigid_link.geometry`, which the rope env builds its scene from).

The link sags: it is drawn as ``LINK_SEGMENTS`` capsules along a parabola through the two grippers whose
midpoint hangs ``link_sag`` metres below the chord, swung sideways by ``link_swing`` radians. The state is
still the two gripper positions; the sag is appearance. Why: the env's capsule rope, held at 72–100 % of its
length, hangs 2–10 cm (10th–90th percentile, at most 13 cm) below its chord and swings ±4 cm sideways in
random-action rollouts of the test tasks (docs/rope.md, *Rope sag*), while a straight link taught the
ensemble to read the grippers where the rope's pixels are: 5–7 cm too low on env frames.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from lvspc_core.contracts.specs import ImageSpec
from lvspc_rigid_link import camera
from lvspc_rigid_link.geometry import ARM_COLOURS, BACK_BLOCK, FRONT_BLOCK, OBSTACLE_COLOUR, ROPE_COLOUR, TABLE_COLOUR

BLOCKS = 3  # box slots 0-2: front block, back block, extra block
BOXES = BLOCKS + 2  # slots 3-4: protrusions on the front and back blocks' inner faces
LINK_SEGMENTS = 4  # capsules along the sagging link
MAX_SAG = 0.12  # metres below the chord at the link's midpoint (the env's rope: up to ~0.13)
MAX_SWING = 0.6  # radians the sag plane turns away from the vertical about the chord
CHUNK = 256  # images per ray-casting pass (bounds memory: about a hundred MB at 64×64)
NOISE_FIELDS = 256
NOISE_SEED = 1234
_FAR_AWAY = 1e6


def _colour(rng: np.random.Generator, count: int, nominal: tuple[float, float, float], near: np.ndarray) -> np.ndarray:
    """Colours near ``nominal`` (±0.12) where ``near``, uniform random elsewhere."""
    close = np.clip(np.asarray(nominal) + rng.uniform(-0.12, 0.12, size=(count, 3)), 0.0, 1.0)
    wild = rng.uniform(0.05, 0.95, size=(count, 3))
    return np.where(near[:, None], close, wild)


class RigidLinkRenderer:
    """Renders ``z = [p_L, p_R]`` as RGB (3 channels) + normalised depth (1 channel), ``float32 [B, 4, H, W]``.

    ``threads``: torch intra-op threads while rendering (None: leave torch's setting alone). ``arms``: draw the
    arm capsules (in 85 % of the images, per side); False for the env's views without the arms, where the
    grippers must be read from the link itself.

    :meth:`rope_points` is the one hook for another rope model's renderer: override it to draw a different
    curve between the grippers in the same scene, under the same randomization.
    """

    def __init__(self, resolution: int = 64, threads: int | None = 1, arms: bool = True) -> None:
        self.resolution = resolution
        self.threads = threads
        self.arms = arms
        self.image_spec = ImageSpec(resolution, resolution, streams=(3, 1), stream_names=("rgb", "depth"))
        h = w = resolution
        self._tan = float(np.tan(np.deg2rad(camera.FOV_DEG) / 2.0))
        rows = (torch.arange(h, dtype=torch.float32) + 0.5)[:, None].expand(h, w).reshape(-1)
        cols = (torch.arange(w, dtype=torch.float32) + 0.5)[None, :].expand(h, w).reshape(-1)
        cam = torch.stack(
            [(2.0 * cols / w - 1.0) * self._tan, (1.0 - 2.0 * rows / h) * self._tan, torch.ones(h * w)], dim=-1
        )
        norm = torch.linalg.vector_norm(cam, dim=-1)
        self._directions = cam / norm[:, None]  # [P, 3] camera frame (right, up, forward)
        self._cos = 1.0 / norm  # each ray's cosine with the optical axis: metric depth = t·cos
        # a fixed bank of noise fields (one seed): each image picks one per channel (appearance "noise_index"),
        # so a row renders the same alone or in a batch without a random generator per image
        bank = torch.Generator().manual_seed(NOISE_SEED)
        self._noise_bank = 2.0 * torch.rand(NOISE_FIELDS, h * w, generator=bank) - 1.0

    # ----------------------------------------------------------------------------------- appearance
    def sample_appearance(self, rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
        near = rng.random(count) < 0.5
        boxes_lo = np.zeros((count, BOXES, 3))
        boxes_hi = np.zeros((count, BOXES, 3))
        active = np.zeros((count, BOXES), dtype=bool)
        gap_centre = rng.uniform(-0.04, 0.04, size=count)
        gap_half = rng.uniform(0.025, 0.06, size=count)
        for slot, (nominal, side) in enumerate(((FRONT_BLOCK, 1.0), (BACK_BLOCK, -1.0))):
            (cx, _, _), (hx, hy, hz) = nominal
            half = np.stack(
                [hx * rng.uniform(0.6, 1.5, count), hy * rng.uniform(0.6, 1.3, count), hz * rng.uniform(0.5, 1.5, count)],
                axis=1,
            )
            centre = np.stack(
                [cx + rng.uniform(-0.06, 0.06, count), half[:, 1], gap_centre + side * (gap_half + half[:, 2])], axis=1
            )
            boxes_lo[:, slot], boxes_hi[:, slot] = centre - half, centre + half
            # a protrusion on the inner face, near the top, somewhere along the block
            p_half = np.stack(
                [rng.uniform(0.01, 0.03, count), rng.uniform(0.01, 0.03, count), rng.uniform(0.005, 0.015, count)], axis=1
            )
            face = centre[:, 2] - side * half[:, 2]
            p_centre = np.stack(
                [
                    centre[:, 0] + rng.uniform(-0.8, 0.8, count) * (half[:, 0] - p_half[:, 0]),
                    2.0 * half[:, 1] - rng.uniform(1.0, 2.0, count) * p_half[:, 1],
                    face - side * p_half[:, 2],
                ],
                axis=1,
            )
            boxes_lo[:, BLOCKS + slot], boxes_hi[:, BLOCKS + slot] = p_centre - p_half, p_centre + p_half
            active[:, BLOCKS + slot] = rng.random(count) < 0.7
        half = rng.uniform(0.03, 0.12, size=(count, 3))
        centre = np.stack([rng.uniform(-0.35, 0.35, count), half[:, 1], rng.uniform(-0.35, 0.4, count)], axis=1)
        boxes_lo[:, 2], boxes_hi[:, 2] = centre - half, centre + half
        number = rng.integers(1, BLOCKS + 1, size=count)
        for i in range(count):
            active[i, rng.choice(BLOCKS, size=number[i], replace=False, p=[0.4, 0.4, 0.2])] = True
        active[:, BLOCKS:] &= active[:, :2]  # no protrusion without its block

        box_colour = _colour(rng, count, OBSTACLE_COLOUR, near)[:, None, :].repeat(BOXES, axis=1)
        box_colour = np.clip(box_colour + rng.uniform(-0.05, 0.05, size=(count, BOXES, 3)), 0.0, 1.0)
        arm_near = near[:, None] & (rng.random((count, 2)) < 0.9)
        arm_colour = np.where(
            arm_near[..., None],
            np.asarray(ARM_COLOURS)[rng.integers(0, 2, size=(count, 2))],
            rng.uniform(0.05, 0.95, size=(count, 2, 3)),
        )
        light = np.stack([rng.uniform(-0.6, 0.6, count), rng.uniform(0.5, 1.0, count), rng.uniform(-0.6, 0.6, count)], 1)
        light /= np.linalg.norm(light, axis=1, keepdims=True)
        return {
            "eye": np.asarray(camera.EYE) + rng.uniform(-0.01, 0.01, size=(count, 3)),
            "target": np.asarray(camera.TARGET) + rng.uniform(-0.01, 0.01, size=(count, 3)),
            "link_radius": rng.uniform(0.007, 0.016, size=count),
            "link_sag": rng.uniform(0.0, MAX_SAG, size=count),
            "link_swing": rng.uniform(-MAX_SWING, MAX_SWING, size=count),
            "link_colour": _colour(rng, count, ROPE_COLOUR, near),
            "box_lower": boxes_lo,
            "box_upper": boxes_hi,
            "box_active": active,
            "box_colour": box_colour,
            "arm_active": (rng.random((count, 2)) < 0.85) & self.arms,  # drawn either way: same numbers after it
            "wrist_radius": rng.uniform(0.035, 0.065, size=(count, 2)),
            "wrist_offset": rng.uniform(0.0, 0.06, size=(count, 2)),
            "wrist_height": rng.uniform(0.10, 0.30, size=(count, 2)),
            "forearm": np.stack(
                [rng.uniform(0.10, 0.35, (count, 2)), rng.uniform(0.0, 0.25, (count, 2)), rng.uniform(-0.25, 0.25, (count, 2))],
                axis=-1,
            ),
            "forearm_radius": rng.uniform(0.04, 0.07, size=(count, 2)),
            "arm_colour": arm_colour,
            "table_colour": _colour(rng, count, TABLE_COLOUR, near),
            "light": light,
            "ambient": rng.uniform(0.3, 0.65, size=count),
            "diffuse": rng.uniform(0.25, 0.7, size=count),
            "rgb_noise": rng.uniform(0.0, 0.06, size=count),
            "depth_noise": rng.uniform(0.0, 0.01, size=count),
            "noise_index": rng.integers(0, NOISE_FIELDS, size=(count, 4)),
        }

    # ----------------------------------------------------------------------------------- rendering
    def rope_points(self, left: torch.Tensor, right: torch.Tensor, appearance: Mapping[str, np.ndarray]) -> torch.Tensor:
        """The points ``float32 [B, K + 1, 3]`` the rope's K capsules join, from the grippers ``left, right [B, 3]``.

        Here the sagging link (:func:`sagging_link`); the capsules take the appearance's ``link_radius`` and
        ``link_colour``, and the arms and boxes are drawn after them whatever K is.
        """
        sag = torch.as_tensor(appearance["link_sag"], dtype=left.dtype)
        swing = torch.as_tensor(appearance["link_swing"], dtype=left.dtype)
        return sagging_link(left, right, sag, swing, LINK_SEGMENTS)

    def render(self, states: np.ndarray, appearance: Mapping[str, np.ndarray]) -> np.ndarray:
        states = np.asarray(states, dtype=np.float64)
        out = np.empty((len(states), *self.image_spec.shape), dtype=np.float32)
        before = torch.get_num_threads()
        if self.threads is not None:
            # many small elementwise ops: intra-op threads gain little and, on busy cores, OpenMP's contention
            # makes 2 threads several times slower than 1 (docs/rope.md, *Known limitations*); restored afterwards
            torch.set_num_threads(self.threads)
        try:
            with torch.inference_mode():
                for start in range(0, len(states), CHUNK):
                    rows = slice(start, start + CHUNK)
                    out[rows] = self._render_chunk(states[rows], {k: np.asarray(v)[rows] for k, v in appearance.items()})
        finally:
            torch.set_num_threads(before)
        return out

    def _render_chunk(self, states: np.ndarray, app: Mapping[str, np.ndarray]) -> np.ndarray:
        f32 = torch.float32
        b, h, w = len(states), self.resolution, self.resolution
        pixels = h * w

        def t(key: str) -> torch.Tensor:
            return torch.as_tensor(app[key], dtype=f32)

        eye = t("eye")
        axes = camera.camera_axes(eye, t("target"), torch.tensor(camera.UP, dtype=f32))  # [B, 3, 3]
        rays = torch.matmul(self._directions, axes)  # [B, P, 3] unit rays (rotations keep the length)
        light = t("light")

        # the table top (y = 0) is under every pixel: start from it
        best = ((0.0 - eye[:, 1])[:, None] / rays[..., 1]).reshape(-1)
        lambert = light[:, 1:2].clamp_min(0.0).expand(b, pixels).reshape(-1).clone()
        index = torch.zeros(b * pixels, dtype=torch.long)

        def cast(lower: torch.Tensor, upper: torch.Tensor, on: torch.Tensor, hit, primitive: int) -> None:
            """Intersect only the rays through the primitive's projected bounding box, keep nearer hits."""
            corners = torch.stack(
                [torch.where(torch.tensor(c, dtype=torch.bool), upper, lower) for c in _CORNERS], dim=1
            )  # [B, 8, 3]
            cam = torch.einsum("bij,bkj->bki", axes, corners - eye[:, None])
            tan = self._tan
            col = (cam[..., 0] / (cam[..., 2] * tan) + 1.0) * 0.5 * w
            row = (1.0 - cam[..., 1] / (cam[..., 2] * tan)) * 0.5 * h
            # pixel rows/cols within one pixel of the projected corners (whole image if a corner is behind)
            behind = (cam[..., 2] <= 1e-3).any(dim=1)
            r0 = torch.where(behind, 0.0, torch.ceil(row.min(1).values - 1.0)).clamp(0, h - 1).long()
            r1 = torch.where(behind, h - 1.0, torch.floor(row.max(1).values + 1.0)).clamp(0, h - 1).long()
            c0 = torch.where(behind, 0.0, torch.ceil(col.min(1).values - 1.0)).clamp(0, w - 1).long()
            c1 = torch.where(behind, w - 1.0, torch.floor(col.max(1).values + 1.0)).clamp(0, w - 1).long()
            spans = on & (r1 >= r0) & (c1 >= c0)
            if not bool(spans.any()):
                return
            # enumerate each image's rectangle inside the batch's largest one: small, unlike a [B, H, W] mask
            tall = int((r1 - r0 + 1)[spans].max())
            wide = int((c1 - c0 + 1)[spans].max())
            rr = r0[:, None] + torch.arange(tall)  # [B, tall]
            cc = c0[:, None] + torch.arange(wide)  # [B, wide]
            valid = (rr <= r1[:, None])[:, :, None] & (cc <= c1[:, None])[:, None, :] & spans[:, None, None]
            flat = (torch.arange(b) * pixels)[:, None, None] + rr[:, :, None] * w + cc[:, None, :]
            sel = flat[valid]
            bi = torch.div(sel, pixels, rounding_mode="floor")
            # index_select / index_copy_: several times faster than advanced indexing here
            hit_t, hit_l = hit(bi, rays.reshape(-1, 3).index_select(0, sel), eye.index_select(0, bi), light.index_select(0, bi))
            closer = hit_t < best.index_select(0, sel)
            keep = sel[closer]
            best.index_copy_(0, keep, hit_t[closer])
            lambert.index_copy_(0, keep, hit_l[closer])
            index.index_fill_(0, keep, primitive)

        z = torch.as_tensor(states, dtype=f32)
        left, right = z[:, :3], z[:, 3:]
        up = torch.tensor([0.0, 1.0, 0.0], dtype=f32)
        arm_on = torch.as_tensor(app["arm_active"])
        always = torch.ones(b, dtype=torch.bool)
        points = self.rope_points(left, right, app)
        segments = points.shape[1] - 1
        capsules = [(points[:, i], points[:, i + 1], t("link_radius"), always) for i in range(segments)]
        for side, end in enumerate((left, right)):
            bottom = end + t("wrist_offset")[:, side, None] * up
            top = end + t("wrist_height")[:, side, None] * up
            reach = t("forearm")[:, side] * torch.tensor([-1.0 if side == 0 else 1.0, 1.0, 1.0])
            capsules.append((bottom, top, t("wrist_radius")[:, side], arm_on[:, side]))
            capsules.append((top, top + reach, t("forearm_radius")[:, side], arm_on[:, side]))
        for i, (pa, pb, radius, on) in enumerate(capsules):
            pad = radius[:, None]
            cast(
                torch.minimum(pa, pb) - pad,
                torch.maximum(pa, pb) + pad,
                on,
                lambda bi, r, o, lt, pa=pa, pb=pb, radius=radius: _capsule(
                    o, r, pa.index_select(0, bi), pb.index_select(0, bi), radius.index_select(0, bi), lt
                ),
                1 + i,
            )
        lower, upper, box_on = t("box_lower"), t("box_upper"), torch.as_tensor(app["box_active"])
        for j in range(BOXES):
            lo, hi = lower[:, j], upper[:, j]
            cast(
                lo,
                hi,
                box_on[:, j],
                lambda bi, r, o, lt, lo=lo, hi=hi: _box(o, r, lo.index_select(0, bi), hi.index_select(0, bi), lt),
                1 + len(capsules) + j,
            )

        arm = t("arm_colour")
        colours = torch.cat(
            [
                t("table_colour")[:, None],
                t("link_colour")[:, None].expand(b, segments, 3),
                arm[:, 0:1].expand(b, 2, 3),
                arm[:, 1:2].expand(b, 2, 3),
                t("box_colour"),
            ],
            dim=1,
        )  # [B, primitives, 3]
        index = index.reshape(b, pixels)
        albedo = torch.gather(colours, 1, index[..., None].expand(b, pixels, 3))
        shade = t("ambient")[:, None] + t("diffuse")[:, None] * lambert.reshape(b, pixels)
        rgb = albedo * shade[..., None]
        depth = (best.reshape(b, pixels) * self._cos - camera.NEAR) / (camera.FAR - camera.NEAR)

        image = torch.cat([rgb.transpose(1, 2), depth[:, None]], dim=1)  # [B, 4, P]
        picks = torch.as_tensor(app["noise_index"], dtype=torch.long).reshape(-1)
        noise = self._noise_bank.index_select(0, picks).reshape(b, 4, pixels)  # in [-1, 1)
        amplitude = torch.stack([t("rgb_noise")] * 3 + [t("depth_noise")], dim=1)[..., None]
        image = (image + amplitude * noise).clamp_(0.0, 1.0)
        return image.reshape(b, 4, h, w).numpy()


def sagging_link(
    left: torch.Tensor, right: torch.Tensor, sag: torch.Tensor, swing: torch.Tensor, segments: int
) -> torch.Tensor:
    """``segments + 1`` points ``[B, segments + 1, 3]`` on the parabola ``a + s(b − a) + 4·sag·s(1 − s)·n``.

    ``n`` is the unit vector perpendicular to the chord in the vertical plane through it, pointing down, turned
    by ``swing`` about the chord; a vertical chord (never reached by the env) falls back to the x axis.
    """
    chord = right - left
    axis = chord / torch.linalg.vector_norm(chord, dim=-1, keepdim=True).clamp_min(1e-9)
    down = torch.tensor([0.0, -1.0, 0.0], dtype=left.dtype).expand_as(left)
    normal = down - (down * axis).sum(-1, keepdim=True) * axis
    length = torch.linalg.vector_norm(normal, dim=-1, keepdim=True)
    fallback = torch.tensor([1.0, 0.0, 0.0], dtype=left.dtype).expand_as(left)
    normal = torch.where(length > 1e-6, normal / length.clamp_min(1e-9), fallback)
    side = torch.linalg.cross(axis, normal)
    normal = torch.cos(swing)[:, None] * normal + torch.sin(swing)[:, None] * side
    s = torch.linspace(0.0, 1.0, segments + 1, dtype=left.dtype)[None, :, None]
    return left[:, None] + s * chord[:, None] + 4.0 * sag[:, None, None] * s * (1.0 - s) * normal[:, None]


#: The 8 corners of a box as (upper?) flags per axis.
_CORNERS = [(i, j, k) for i in (False, True) for j in (False, True) for k in (False, True)]


def _capsule(
    eye: torch.Tensor, rays: torch.Tensor, pa: torch.Tensor, pb: torch.Tensor, radius: torch.Tensor, light: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Nearest hit distance ``[N]`` (``_FAR_AWAY`` on a miss) of N rays with their capsules, and the Lambert term.

    The capsule is the union of a finite cylinder (body) and two spheres (caps); the nearest entry point of a
    union of convex shapes seen from outside is the nearest of their entry points.
    """
    ba = pb - pa
    oa = eye - pa
    baba = _dot(ba, ba)
    baoa = _dot(ba, oa)
    oaoa = _dot(oa, oa)
    r2 = radius * radius
    bard = _dot(rays, ba)
    rdoa = _dot(rays, oa)
    a = baba - bard * bard
    bq = baba * rdoa - baoa * bard
    c = baba * oaoa - baoa * baoa - r2 * baba
    disc = bq * bq - a * c
    safe_a = torch.where(a > 1e-12, a, torch.ones_like(a))
    t_body = (-bq - disc.clamp_min(0.0).sqrt()) / safe_a
    y = baoa + t_body * bard
    body = (disc >= 0) & (a > 1e-12) & (y > 0) & (y < baba) & (t_body > 0)
    best = torch.where(body, t_body, torch.full_like(t_body, _FAR_AWAY))
    for centre in (pa, pb):
        oc = eye - centre
        bc = _dot(rays, oc)
        dc = bc * bc - (_dot(oc, oc) - r2)
        t_cap = -bc - dc.clamp_min(0.0).sqrt()
        best = torch.where((dc >= 0) & (t_cap > 0) & (t_cap < best), t_cap, best)
    # normal = (hit − nearest axis point) / r with hit = eye + t·ray, the axis point pa + s·ba
    s = ((baoa + best * bard) / baba.clamp_min(1e-12)).clamp(0.0, 1.0)
    normal = (oa + best[:, None] * rays - s[:, None] * ba) / radius[:, None]
    return best, _dot(normal, light).clamp(0.0, 1.0)


def _box(
    eye: torch.Tensor, rays: torch.Tensor, lower: torch.Tensor, upper: torch.Tensor, light: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Slab test of N rays against their axis-aligned boxes: entry distance (``_FAR_AWAY`` on a miss), Lambert."""
    inv = 1.0 / torch.where(rays.abs() < 1e-9, torch.full_like(rays, 1e-9), rays)
    t1 = (lower - eye) * inv
    t2 = (upper - eye) * inv
    t_near, axis = torch.minimum(t1, t2).max(dim=-1)
    t_far = torch.maximum(t1, t2).min(dim=-1).values
    hit = (t_near <= t_far) & (t_near > 0)
    # the entry face's outward normal is −sign(ray) along the entry axis
    component = torch.gather(rays, -1, axis[:, None])[:, 0]
    n_dot_l = -torch.sign(component) * torch.gather(light, -1, axis[:, None])[:, 0]
    return torch.where(hit, t_near, torch.full_like(t_near, _FAR_AWAY)), n_dot_l.clamp(0.0, 1.0)


def _dot(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:
    """Row-wise dot product of ``[N, 3]`` tensors (faster than ``(a * b).sum(-1)`` for a length-3 axis)."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]
