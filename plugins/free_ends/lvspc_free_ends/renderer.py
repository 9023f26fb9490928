"""RGBD images of the two free ends: the rope of the env's length hanging between them, in the rigid link's scene.

The scene, the camera, the ray caster and the domain randomization are the rigid-link renderer's
(:class:`lvspc_rigid_link.RigidLinkRenderer`); only the rope differs, through its ``rope_points`` hook. The rope is
``ROPE_CAPSULES`` capsules of the appearance's radius (randomized around the env's 1 cm, as for the link)
joining points evenly spaced along the hanging curve of ``ROPE_LENGTH`` through the two ends
(:func:`lvspc_free_ends.curve.hanging_curve`), straight once the ends are a rope's length apart. Here the sag is
the state's, so the link's randomized ``link_sag`` is dropped from the appearance; the sideways swing stays
(the env's rope swings ±4 cm about its chord under random actions): the curve turns about the chord by
``link_swing``. Where the curve would pass below the table the rope lies on it (points lifted to one radius
above the table top), as the env's rope does.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import torch

from lvspc_free_ends.curve import hanging_curve
from lvspc_rigid_link import RigidLinkRenderer
from lvspc_rope.geometry import ROPE_LENGTH, TABLE_TOP

#: Capsules along the rope: with the ends half its length apart the curve sags 0.2 m, and 12 chords stay within
#: 4 mm of it, under a pixel at 128×128 (5-7 mm; 11-14 mm at 64×64); they render as fast as the link's 4.
ROPE_CAPSULES = 12


class FreeEndsRenderer(RigidLinkRenderer):
    """Renders ``z = [p_L, p_R]`` as RGB + normalised depth, ``float32 [B, 4, H, W]``, the rope hanging between."""

    def sample_appearance(self, rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
        appearance = super().sample_appearance(rng, count)
        del appearance["link_sag"]  # the sag follows from the state here
        return appearance

    def rope_points(self, left: torch.Tensor, right: torch.Tensor, appearance: Mapping[str, np.ndarray]) -> torch.Tensor:
        curve = hanging_curve(left, right, ROPE_LENGTH, ROPE_CAPSULES + 1)
        chord = (right - left).to(torch.float64)
        axis = chord / torch.linalg.vector_norm(chord, dim=-1, keepdim=True).clamp_min(1e-9)
        offset = curve - left.to(torch.float64)[:, None]
        off_chord = offset - (offset * axis[:, None]).sum(-1, keepdim=True) * axis[:, None]
        swing = torch.as_tensor(appearance["link_swing"], dtype=torch.float64)[:, None, None]
        turned = (torch.cos(swing) - 1.0) * off_chord + torch.sin(swing) * torch.linalg.cross(axis[:, None].expand_as(off_chord), off_chord, dim=-1)
        points = curve + turned
        radius = torch.as_tensor(appearance["link_radius"], dtype=torch.float64)[:, None]
        points[..., 1] = torch.maximum(points[..., 1], TABLE_TOP + radius)
        return points.to(left.dtype)
