"""The overhead RGBD camera as PyBullet needs it: view and projection matrices, projecting world points.

The camera's pose is :mod:`lvspc_rigid_link.camera`'s (the renderer the rope env pairs with), so the env's
images and the renders the ensemble learns from are taken from one definition; the rope tests check that a
known point projects where PyBullet's TinyRenderer draws it. Depth is returned as normalised metric depth
along the optical axis: ``(d - near) / (far - near)`` in [0, 1], after linearising PyBullet's depth buffer
with ``far·near / (far - (far - near)·b)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvspc_rigid_link.camera import EYE, FAR, FOV_DEG, NEAR, TARGET, UP


@dataclass(frozen=True)
class Camera:
    """A pinhole camera in OpenGL conventions (what PyBullet's renderers implement)."""

    width: int
    height: int
    eye: tuple[float, float, float] = EYE
    target: tuple[float, float, float] = TARGET
    up: tuple[float, float, float] = UP
    fov_deg: float = FOV_DEG
    near: float = NEAR
    far: float = FAR

    def rotation(self) -> np.ndarray:
        """Rows: camera right, up and backward axes in world coordinates (camera looks along −backward)."""
        forward = np.asarray(self.target, dtype=np.float64) - np.asarray(self.eye, dtype=np.float64)
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, np.asarray(self.up, dtype=np.float64))
        right /= np.linalg.norm(right)
        true_up = np.cross(right, forward)
        return np.stack([right, true_up, -forward])

    def view_matrix(self) -> list[float]:
        """Column-major 4×4 world→camera matrix, as ``pybullet.computeViewMatrix`` returns it."""
        r = self.rotation()
        m = np.eye(4)
        m[:3, :3] = r
        m[:3, 3] = -r @ np.asarray(self.eye, dtype=np.float64)
        return m.T.reshape(-1).tolist()

    def projection_matrix(self) -> list[float]:
        """Column-major OpenGL perspective matrix, as ``pybullet.computeProjectionMatrixFOV`` returns it."""
        f = 1.0 / np.tan(np.deg2rad(self.fov_deg) / 2.0)
        aspect = self.width / self.height
        n, fa = self.near, self.far
        m = np.zeros((4, 4))
        m[0, 0] = f / aspect
        m[1, 1] = f
        m[2, 2] = (fa + n) / (n - fa)
        m[2, 3] = 2.0 * fa * n / (n - fa)
        m[3, 2] = -1.0
        return m.T.reshape(-1).tolist()

    def project(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World points ``[..., 3]`` → (row, column) in pixels (continuous; pixel i spans [i, i+1)) and depth."""
        p = np.asarray(points, dtype=np.float64)
        cam = (p - np.asarray(self.eye)) @ self.rotation().T
        depth = -cam[..., 2]
        t = np.tan(np.deg2rad(self.fov_deg) / 2.0)
        aspect = self.width / self.height
        ndc_x = cam[..., 0] / (depth * t * aspect)
        ndc_y = cam[..., 1] / (depth * t)
        col = (ndc_x + 1.0) * 0.5 * self.width
        row = (1.0 - ndc_y) * 0.5 * self.height
        return row, col, depth

    def linear_depth(self, buffer: np.ndarray) -> np.ndarray:
        """PyBullet's non-linear depth buffer value → metric depth along the optical axis."""
        return self.far * self.near / (self.far - (self.far - self.near) * buffer)

    def normalised_depth(self, metric: np.ndarray) -> np.ndarray:
        return np.clip((metric - self.near) / (self.far - self.near), 0.0, 1.0)
