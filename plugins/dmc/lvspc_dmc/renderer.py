"""The ``cartpole`` simple model's states drawn in dm_control's own cart-pole scene, from the env's camera.

The renderer poses DMC's cart-pole (slider at the cart's x, hinge at the pole's angle, the pole's capsule
stretched to the state's length) and renders it with the same call the env uses, so camera, lighting and
geometry are the env's by construction. Domain randomization tints the scene's materials and adds pixel
noise; the state-to-pixel map is never randomized.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
from dm_control.suite import cartpole
from lvspc_cartpole import RAIL_Y

from lvspc_dmc.env import CAMERA_ID
from lvspc_dmc.suite import image_spec

#: Per-channel tint of every material, and the pixel noise's standard deviation.
TINT_RANGE = (0.7, 1.3)
NOISE_STD = 0.02


def dmc_pose(states: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Model states ``[B, 5]`` → DMC's slider position, hinge angle (0 upright, + tips towards +x) and pole
    length: the pole points from the cart at ``(p_x_cart, RAIL_Y)`` to the mass."""
    z = np.asarray(states, dtype=np.float64)
    dx, dy = z[:, 1] - z[:, 0], z[:, 2] - RAIL_Y
    return z[:, 0], np.arctan2(dx, dy), np.hypot(dx, dy)


class CartpoleSceneRenderer:
    """Images ``float32 [B, 3, size, size]`` of cart-pole states, one sampled appearance per row."""

    def __init__(self, size: int = 64) -> None:
        self.size = size
        self.image_spec = image_spec(size)
        self._physics = cartpole.Physics.from_xml_string(*cartpole.get_model_and_assets())
        model = self._physics.model
        self._pole = model.name2id("pole_1", "geom")
        self._rgba = model.mat_rgba.copy()
        self._pole_size, self._pole_pos = model.geom_size[self._pole].copy(), model.geom_pos[self._pole].copy()

    def sample_appearance(self, rng: np.random.Generator, count: int) -> dict[str, np.ndarray]:
        return {
            "tint": rng.uniform(*TINT_RANGE, size=(count, *self._rgba[:, :3].shape)),
            "noise": rng.normal(0.0, NOISE_STD, size=(count, *self.image_spec.shape)),
        }

    def render(self, states: np.ndarray, appearance: Mapping[str, np.ndarray]) -> np.ndarray:
        physics, model = self._physics, self._physics.model
        frames = []
        try:
            for x, angle, length, tint in zip(*dmc_pose(states), appearance["tint"], strict=True):
                model.mat_rgba[:, :3] = np.clip(self._rgba[:, :3] * tint, 0.0, 1.0)
                model.geom_size[self._pole, 1] = 0.5 * length  # the capsule's half-length, centred on the pole
                model.geom_pos[self._pole, 2] = 0.5 * length
                with physics.reset_context():  # sets the pose and runs mj_forward (camera poses included)
                    physics.named.data.qpos["slider"] = x
                    physics.named.data.qpos["hinge_1"] = angle
                frames.append(physics.render(height=self.size, width=self.size, camera_id=CAMERA_ID))
        finally:
            model.mat_rgba[:], model.geom_size[self._pole], model.geom_pos[self._pole] = self._rgba, self._pole_size, self._pole_pos
        images = np.stack(frames).transpose(0, 3, 1, 2).astype(np.float32) / np.float32(255.0)
        return np.clip(images + appearance["noise"], 0.0, 1.0).astype(np.float32)
