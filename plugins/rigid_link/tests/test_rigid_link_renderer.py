"""The renderer draws what the camera says: a known point lands on the pixel the rope env's camera puts it at,
depth is metric depth normalised like the env's, and each randomized part shows up where it should."""

from __future__ import annotations

import numpy as np
import pytest

from lvspc_rigid_link import camera
import torch

from lvspc_rigid_link.renderer import BLOCKS, BOXES, RigidLinkRenderer, sagging_link

#: The same world point and expected pixel as plugins/rope/tests/test_rope_env.py (the env's camera):
#: straight-down pinhole at height 1.25, 40° vertical FOV, image up = −z, 64×64.
POINT = np.array([0.2, 0.1, 0.15])
EXPECTED_ROW_COL_64 = (
    (1.0 + 0.1 / (1.15 * np.tan(np.deg2rad(20.0)))) * 32.0,
    (1.0 + 0.2 / (1.15 * np.tan(np.deg2rad(20.0)))) * 32.0,
)


@pytest.fixture(scope="module")
def renderer() -> RigidLinkRenderer:
    return RigidLinkRenderer(64)


def plain(renderer: RigidLinkRenderer, count: int = 1) -> dict[str, np.ndarray]:
    """An appearance with nominal camera, no boxes, no arms, no noise, no sag, fixed light and colours."""
    app = renderer.sample_appearance(np.random.default_rng(0), count)
    app["eye"][:] = camera.EYE
    app["target"][:] = camera.TARGET
    app["box_active"][:] = False
    app["arm_active"][:] = False
    app["link_sag"][:] = 0.0
    app["rgb_noise"][:] = 0.0
    app["depth_noise"][:] = 0.0
    app["table_colour"][:] = (0.2, 0.2, 0.2)
    app["link_colour"][:] = (1.0, 0.0, 0.0)
    app["light"][:] = (0.0, 1.0, 0.0)
    app["ambient"][:] = 0.5
    app["diffuse"][:] = 0.5
    return app


def test_projection_matches_the_env_camera() -> None:
    row, col = camera.project(POINT, 64, 64)
    np.testing.assert_allclose((row, col), EXPECTED_ROW_COL_64, atol=1e-9)


def test_link_is_drawn_where_it_projects(renderer: RigidLinkRenderer) -> None:
    app = plain(renderer)
    app["link_radius"][:] = 0.012
    # a short link centred on POINT, along x
    state = np.concatenate([POINT - [0.03, 0, 0], POINT + [0.03, 0, 0]])[None]
    image = renderer.render(state, app)[0]
    red = (image[0] > 0.5) & (image[1] < 0.1)
    rows, cols = np.nonzero(red)
    assert red.sum() > 4
    np.testing.assert_allclose((rows.mean() + 0.5, cols.mean() + 0.5), EXPECTED_ROW_COL_64, atol=0.75)
    # the top of the link is 1.25 − (0.1 + r) below the camera, the table 1.25 (normalised over [0.5, 1.5])
    top = image[3][int(EXPECTED_ROW_COL_64[0]), int(EXPECTED_ROW_COL_64[1])]
    np.testing.assert_allclose(top, (1.25 - 0.112 - 0.5) / 1.0, atol=2e-3)
    centre_ray_depth = image[3][0, 0] * 1.0 + 0.5  # corner pixel: metric depth of the table along the axis
    np.testing.assert_allclose(centre_ray_depth, 1.25, atol=1e-5)


def test_box_top_depth_and_lambert_shade(renderer: RigidLinkRenderer) -> None:
    app = plain(renderer)
    app["box_active"][:, 0] = True
    app["box_lower"][:, 0] = (-0.1, 0.0, -0.1)
    app["box_upper"][:, 0] = (0.1, 0.3, 0.1)
    app["box_colour"][:, 0] = (0.0, 0.0, 1.0)
    far = np.array([[0.3, 0.05, 0.4, 0.35, 0.05, 0.4]])  # the link out of the way, near the image's edge
    image = renderer.render(far, app)[0]
    np.testing.assert_allclose(image[3, 30:34, 30:34], 1.25 - 0.3 - 0.5, atol=1e-5)
    # light straight down: the top face gets ambient + diffuse = 1.0 of its colour, the table likewise
    np.testing.assert_allclose(image[:3, 32, 32], (0.0, 0.0, 1.0), atol=1e-6)
    np.testing.assert_allclose(image[:3, 2, 2], (0.2, 0.2, 0.2), atol=1e-6)


def test_randomized_obstacles_and_arms(renderer: RigidLinkRenderer) -> None:
    app = renderer.sample_appearance(np.random.default_rng(5), 400)
    blocks = app["box_active"][:, :BLOCKS].sum(axis=1)
    assert set(np.unique(blocks)) == {1, 2, 3}
    protrusion_without_block = app["box_active"][:, BLOCKS:BOXES] & ~app["box_active"][:, :2]
    assert not protrusion_without_block.any()
    # protrusions sit on their block's inner face: they touch the block and stick into the gap
    front = app["box_active"][:, BLOCKS]
    np.testing.assert_allclose(app["box_upper"][front, BLOCKS, 2], app["box_lower"][front, 0, 2], atol=1e-12)
    assert 0.6 < app["arm_active"].mean() < 0.95


def test_the_armless_renderer_draws_no_arms_and_the_same_scene_otherwise(renderer: RigidLinkRenderer) -> None:
    armless = RigidLinkRenderer(64, arms=False)
    with_arms = renderer.sample_appearance(np.random.default_rng(5), 50)
    without = armless.sample_appearance(np.random.default_rng(5), 50)
    assert with_arms["arm_active"].any() and not without["arm_active"].any()
    for key in set(with_arms) - {"arm_active"}:  # the same random numbers, whether the arms are drawn or not
        np.testing.assert_array_equal(with_arms[key], without[key])


def test_sagging_link_is_a_parabola_below_the_chord() -> None:
    left = torch.tensor([[-0.2, 0.3, 0.05]], dtype=torch.float64)
    right = torch.tensor([[0.2, 0.2, -0.05]], dtype=torch.float64)
    for swing in (0.0, 0.5):
        points = sagging_link(left, right, torch.tensor([0.08], dtype=torch.float64), torch.tensor([swing], dtype=torch.float64), 4)[0]
        np.testing.assert_allclose(points[0], left[0]), np.testing.assert_allclose(points[-1], right[0])
        offset = (points[2] - 0.5 * (left[0] + right[0])).numpy()
        chord = (right - left)[0].numpy()
        np.testing.assert_allclose(np.linalg.norm(offset), 0.08, atol=1e-12)
        np.testing.assert_allclose(offset @ chord, 0.0, atol=1e-12)
        # the sag plane turns by the swing from straight down (the down vector's part across the chord)
        down = np.array([0.0, -1.0, 0.0]) - (np.array([0.0, -1.0, 0.0]) @ chord) / (chord @ chord) * chord
        np.testing.assert_allclose(offset @ down / (0.08 * np.linalg.norm(down)), np.cos(swing), atol=1e-12)
        # a quarter of the way along, a parabola hangs 4·s(1 − s) = 3/4 of its midpoint sag
        quarter = (points[1] - (0.75 * left[0] + 0.25 * right[0])).numpy()
        np.testing.assert_allclose(np.linalg.norm(quarter), 0.06, atol=1e-12)


def test_sagging_link_is_drawn_below_the_straight_one(renderer: RigidLinkRenderer) -> None:
    app = plain(renderer, 2)
    app["link_radius"][:] = 0.012
    app["link_sag"][1] = 0.05
    app["link_swing"][:] = 0.0
    # a link along x through POINT, seen from above: sag moves its middle towards the camera's far side in depth
    state = np.concatenate([POINT - [0.15, 0, 0], POINT + [0.15, 0, 0]])
    straight, sagging = renderer.render(np.stack([state, state]), app)
    row, col = (int(v) for v in EXPECTED_ROW_COL_64)
    np.testing.assert_allclose(straight[3, row, col], (1.25 - 0.112 - 0.5) / 1.0, atol=2e-3)
    np.testing.assert_allclose(sagging[3, row, col], (1.25 - 0.062 - 0.5) / 1.0, atol=2e-3)
    assert sagging[0, row, col] > 0.5 and sagging[1, row, col] < 0.1  # still the link's colour
