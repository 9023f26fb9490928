"""The rendered rope lies on the projected hanging curve: its pixels along it (swung about the chord as the
appearance says), its depth down to the curve's lowest point, on the table where the curve would pass below it,
and a taut rope drawn as the rigid link draws its straight link."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from lvspc_free_ends.curve import hanging_curve
from lvspc_free_ends.renderer import FreeEndsRenderer
from lvspc_rigid_link import RigidLinkRenderer, camera
from lvspc_rope.geometry import ROPE_LENGTH

SIZE = 128
RADIUS = 0.01


@pytest.fixture(scope="module")
def renderer() -> FreeEndsRenderer:
    return FreeEndsRenderer(SIZE)


def plain(renderer: FreeEndsRenderer, swing: float) -> dict[str, np.ndarray]:
    """Nominal camera, no boxes, no arms, no noise, light from above, a red rope on a grey table."""
    app = renderer.sample_appearance(np.random.default_rng(0), 1)
    app["eye"][:] = camera.EYE
    app["target"][:] = camera.TARGET
    app["box_active"][:] = False
    app["arm_active"][:] = False
    app["rgb_noise"][:] = 0.0
    app["depth_noise"][:] = 0.0
    app["table_colour"][:] = (0.2, 0.2, 0.2)
    app["link_colour"][:] = (1.0, 0.0, 0.0)
    app["link_radius"][:] = RADIUS
    app["link_swing"][:] = swing
    app["light"][:] = (0.0, 1.0, 0.0)
    app["ambient"][:] = 0.5
    app["diffuse"][:] = 0.5
    return app


def expected_rope(left: np.ndarray, right: np.ndarray, swing: float) -> np.ndarray:
    """The hanging curve, densely, turned by ``swing`` about the chord (scipy's rotation, not the renderer's)."""
    curve = hanging_curve(torch.tensor(left[None]), torch.tensor(right[None]), ROPE_LENGTH, 2001)[0].numpy()
    axis = (right - left) / np.linalg.norm(right - left)
    return left + Rotation.from_rotvec(swing * axis).apply(curve - left)


def rope_pixels(image: np.ndarray) -> np.ndarray:
    """(row, col) of the red rope's pixels."""
    return np.argwhere(image[0] > image[1] + 0.2)


def metric_depth(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    return camera.NEAR + image[3][pixels[:, 0], pixels[:, 1]] * (camera.FAR - camera.NEAR)


@pytest.mark.parametrize("swing", [0.0, 0.5, -0.6])
def test_a_slack_ropes_pixels_lie_on_its_projected_curve_and_hang_below_its_ends(renderer, swing: float) -> None:
    left, right = np.array([-0.18, 0.38, 0.10]), np.array([0.07, 0.36, 0.14])  # 0.25 m: half the rope's length
    image = renderer.render(np.concatenate([left, right])[None], plain(renderer, swing))[0]
    pixels = rope_pixels(image)
    rope = expected_rope(left, right, swing)
    rows, cols = camera.project(rope, SIZE, SIZE)
    centres = pixels + 0.5
    to_curve = np.sqrt((centres[:, None, 0] - rows[None]) ** 2 + (centres[:, None, 1] - cols[None]) ** 2).min(axis=1)
    pixel_size = 2.0 * np.tan(np.deg2rad(camera.FOV_DEG) / 2.0) * (camera.EYE[1] - rope[:, 1].max()) / SIZE
    assert to_curve.max() <= RADIUS / pixel_size + 1.0  # every rope pixel within a radius (and a pixel) of it
    from_curve = np.sqrt((rows[:, None] - centres[None, :, 0]) ** 2 + (cols[:, None] - centres[None, :, 1]) ** 2).min(axis=1)
    assert from_curve.max() <= 1.5  # and the whole curve drawn
    # the optical axis is vertical: a pixel's depth is the camera's height above the rope's top there
    lowest = rope[:, 1].min()
    assert metric_depth(image, pixels).max() == pytest.approx(camera.EYE[1] - lowest - RADIUS, abs=0.006)
    assert lowest < min(left[1], right[1]) - 0.1  # half a rope apart, it hangs well below the segment


def test_a_rope_whose_curve_passes_below_the_table_lies_on_it(renderer) -> None:
    left, right = np.array([-0.125, 0.08, 0.1]), np.array([0.125, 0.08, 0.1])  # would sag 0.2 m: 0.12 m under the table
    image = renderer.render(np.concatenate([left, right])[None], plain(renderer, 0.0))[0]
    pixels = rope_pixels(image)
    resting = pixels[np.abs((pixels[:, 1] + 0.5) - SIZE / 2) < 4]  # the middle columns
    assert len(resting) > 0  # drawn there, not hidden under the table
    depth = metric_depth(image, resting)
    assert depth.min() == pytest.approx(camera.EYE[1] - 2 * RADIUS, abs=0.002)  # its top, one diameter up
    assert depth.max() < camera.EYE[1]  # its sides above the table too


def test_a_taut_rope_is_drawn_as_the_rigid_link_draws_its_straight_link() -> None:
    """Full extension, the full randomized scene (blocks, protrusions, arms, noise): the same frames as the
    rigid link's renderer with its sag off, up to the capsule joints along the one straight line."""
    free, rigid = FreeEndsRenderer(64), RigidLinkRenderer(64)
    rng = np.random.default_rng(5)
    count = 32
    centre = rng.uniform([-0.1, 0.1, -0.1], [0.1, 0.4, 0.3], size=(count, 3))
    direction = rng.normal(size=(count, 3)) * [1.0, 0.2, 0.4]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    states = np.concatenate([centre - 0.5 * ROPE_LENGTH * direction, centre + 0.5 * ROPE_LENGTH * direction], axis=1)
    app = rigid.sample_appearance(np.random.default_rng(6), count)
    app["link_sag"][:] = 0.0
    mine = free.render(states, {k: v for k, v in app.items() if k != "link_sag"})
    theirs = rigid.render(states, app)
    differ = np.abs(mine - theirs).max(axis=1) > 1e-3
    assert differ.mean() < 1e-3, f"{differ.sum()} of {differ.size} pixels differ"
