"""The rope task's overhead RGBD camera: its pose, its names, and rays per pixel for the rigid-link renderer.

The one definition of the camera: the rope env (lvspc-rope) builds its PyBullet matrices and its env names
from these numbers and :func:`camera_name`, so a renderer and an env pair exactly when they see the same
view. OpenGL conventions, as PyBullet's renderers: pixel (row, col) spans [row, row+1) × [col, col+1), row 0
at the top of the image; depth is metric depth along the optical axis, normalised over [near, far].
"""

from __future__ import annotations

import numpy as np
import torch

EYE: tuple[float, float, float] = (0.0, 1.25, 0.05)
TARGET: tuple[float, float, float] = (0.0, 0.0, 0.05)
UP: tuple[float, float, float] = (0.0, 0.0, -1.0)
FOV_DEG = 40.0
NEAR = 0.5
FAR = 1.5


#: Suffix of the camera name of the rope env's views without the arms (``rope_armless``).
ARMLESS = "-armless"


def camera_name(resolution: int, arms: bool = True) -> str:
    """The name of the square overhead view of ``resolution`` pixels, with or without the arms in it."""
    return f"rope/overhead{resolution}" + ("" if arms else ARMLESS)


def camera_axes(eye: torch.Tensor, target: torch.Tensor, up: torch.Tensor) -> torch.Tensor:
    """``[..., 3, 3]``: rows right, true up and forward (viewing direction), in world coordinates."""
    forward = target - eye
    forward = forward / torch.linalg.vector_norm(forward, dim=-1, keepdim=True)
    right = torch.linalg.cross(forward, up.expand_as(forward), dim=-1)
    right = right / torch.linalg.vector_norm(right, dim=-1, keepdim=True)
    true_up = torch.linalg.cross(right, forward, dim=-1)
    return torch.stack([right, true_up, forward], dim=-2)


def pixel_rays(
    eye: torch.Tensor, target: torch.Tensor, fov_deg: torch.Tensor, height: int, width: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Unit ray directions ``[B, H·W, 3]`` through pixel centres, and each ray's cosine with the optical axis."""
    dtype, device = eye.dtype, eye.device
    axes = camera_axes(eye, target, torch.tensor(UP, dtype=dtype, device=device))  # [B, 3, 3]
    t = torch.tan(torch.deg2rad(fov_deg) / 2.0)[:, None]  # [B, 1]
    rows = (torch.arange(height, dtype=dtype, device=device) + 0.5) / height
    cols = (torch.arange(width, dtype=dtype, device=device) + 0.5) / width
    ndc_y = (1.0 - 2.0 * rows)[:, None].expand(height, width).reshape(1, -1)
    ndc_x = (2.0 * cols - 1.0)[None, :].expand(height, width).reshape(1, -1)
    aspect = width / height
    cx, cy = ndc_x * t * aspect, ndc_y * t  # [B, HW]: camera-frame direction (cx, cy, 1 forward)
    rays = cx[..., None] * axes[:, None, 0] + cy[..., None] * axes[:, None, 1] + axes[:, None, 2]
    norm = torch.linalg.vector_norm(rays, dim=-1, keepdim=True)
    return rays / norm, 1.0 / norm[..., 0]


def project(points: np.ndarray, height: int, width: int) -> tuple[np.ndarray, np.ndarray]:
    """World points ``[..., 3]`` → continuous (row, col) in the nominal camera."""
    axes = camera_axes(
        torch.tensor(EYE, dtype=torch.float64), torch.tensor(TARGET, dtype=torch.float64), torch.tensor(UP, dtype=torch.float64)
    ).numpy()
    cam = (np.asarray(points, dtype=np.float64) - np.asarray(EYE)) @ axes.T
    t = np.tan(np.deg2rad(FOV_DEG) / 2.0)
    ndc_x = cam[..., 0] / (cam[..., 2] * t * width / height)
    ndc_y = cam[..., 1] / (cam[..., 2] * t)
    return (1.0 - ndc_y) * 0.5 * height, (ndc_x + 1.0) * 0.5 * width
