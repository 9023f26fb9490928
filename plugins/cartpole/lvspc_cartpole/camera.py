"""The tether env's front camera, as a world-to-pixel map: its one definition.

The renderer must draw a cart-pole exactly where the tether env's camera would see a tethered mass in the
same state, otherwise the CNN trained on renders would be biased on env images. So the view (orthographic,
5 cm per pixel) and its name live here once: the tether env (lvspc-tether) builds its MuJoCo camera from
them and the gusty env (lvspc-gusty) draws through them, each importing them from ``lvspc_cartpole``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lvspc_core.contracts.specs import ImageSpec

#: Camera name shared with the tether env: a renderer and an env pair when camera and image spec agree.
FRONT_CAMERA = "tether/front"


@dataclass(frozen=True)
class FrontView:
    """Orthographic view: world x ∈ [x_min, x_max] → columns 0..width, y ∈ [y_min, y_max] → rows height..0."""

    x_min: float = -1.6
    x_max: float = 1.6
    y_min: float = -1.4
    y_max: float = 1.8
    height: int = 64
    width: int = 64

    def __post_init__(self) -> None:
        if not (self.x_max > self.x_min and self.y_max > self.y_min and self.height > 0 and self.width > 0):
            raise ValueError(f"FrontView needs a non-empty window and image, got {self}")
        if not np.isclose(self.pixel_size_x, self.pixel_size_y):
            raise ValueError("FrontView pixels must be square (one pixel size serves anti-aliasing)")

    @property
    def pixel_size_x(self) -> float:
        return (self.x_max - self.x_min) / self.width

    @property
    def pixel_size_y(self) -> float:
        return (self.y_max - self.y_min) / self.height

    @property
    def pixel_size(self) -> float:
        """Metres per pixel (0.05 for the agreed view)."""
        return self.pixel_size_x

    @property
    def image_spec(self) -> ImageSpec:
        return ImageSpec(self.height, self.width, streams=(1,), stream_names=("gray",))

    def column_centres(self) -> np.ndarray:
        """World x of each column's centre, ``[width]``."""
        return self.x_min + (np.arange(self.width) + 0.5) * self.pixel_size_x

    def row_centres(self) -> np.ndarray:
        """World y of each row's centre, ``[height]`` (row 0 is the top, y = y_max)."""
        return self.y_max - (np.arange(self.height) + 0.5) * self.pixel_size_y

    def world_to_pixel(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Continuous (row, col) of world points; integer values are pixel centres."""
        col = (np.asarray(x) - self.x_min) / self.pixel_size_x - 0.5
        row = (self.y_max - np.asarray(y)) / self.pixel_size_y - 0.5
        return row, col

    def contains(self, x: np.ndarray, y: np.ndarray, margin: float = 0.0) -> np.ndarray:
        """Whether world points lie inside the view, at least ``margin`` metres from its edges."""
        x, y = np.asarray(x), np.asarray(y)
        return (
            (x >= self.x_min + margin)
            & (x <= self.x_max - margin)
            & (y >= self.y_min + margin)
            & (y <= self.y_max - margin)
        )


#: The view every cart-pole renderer of this plugin uses (the tether env's ``"tether/front"`` camera).
FRONT_VIEW = FrontView()
