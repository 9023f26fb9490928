"""The renderer draws each part where the tether env's camera sees it, with the area it should have.

Each test isolates one part: no gradient, no noise, no distractors, and every other part removed by giving
it a negative size (its signed distance is then positive everywhere, so it covers nothing, not even its
anti-aliasing ramp). The image minus the background is that part's coverage alone; its centroid and area
are compared with the pixel map of the agreed camera and with the shape's analytic area.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lvspc_cartpole.camera import FRONT_VIEW
from lvspc_cartpole.renderer import APPEARANCE_KEYS, CartPoleRenderer

RENDERER = CartPoleRenderer()
BACKGROUND = 0.2
PIXEL_AREA = FRONT_VIEW.pixel_size**2


REMOVED = -1.0  # a size that makes a part cover no pixel


def plain_appearance(count: int = 1, **overrides: float) -> dict[str, np.ndarray]:
    """A uniform background and no part at all; ``overrides`` set single values (e.g. bring one part back)."""
    a = RENDERER.sample_appearance(np.random.default_rng(0), count)
    a["background"][:] = BACKGROUND
    for key in ("gradient_x", "gradient_y", "noise_std", "distractor_visible", "pole_bend"):
        a[key][:] = 0.0
    for key in ("rail_half_width", "cart_half_width", "cart_half_height", "pole_radius", "mass_radius"):
        a[key][:] = REMOVED
    for key, value in overrides.items():
        a[key][:] = value
    return a


def part(state: list[float], **overrides: float) -> np.ndarray:
    image = RENDERER.render(np.array([state]), plain_appearance(**overrides))[0, 0].astype(np.float64)
    return image - BACKGROUND


def centroid(weights: np.ndarray) -> tuple[float, float]:
    rows, cols = np.indices(weights.shape)
    total = weights.sum()
    return float((rows * weights).sum() / total), float((cols * weights).sum() / total)


#: radius (m) → (centroid tolerance in px, relative area tolerance)
DISK_TOLERANCES = {0.05: (0.08, 0.07), 0.08: (0.05, 0.03), 0.14: (0.04, 0.02), 0.3: (0.02, 0.008)}


@settings(max_examples=40, deadline=None)
@given(
    x=st.floats(-1.2, 1.2),
    y=st.floats(-1.0, 1.4),
    radius=st.sampled_from(sorted(DISK_TOLERANCES)),
)
def test_mass_disk_is_centred_on_p_mass_with_its_area(x: float, y: float, radius: float) -> None:
    """Coverage sampled at pixel centres is exact for straight edges only, so small disks are slightly off
    (measured over 300 random positions: 1 px radius ±5% area, 0.06 px; 6 px radius ±0.5%, 0.013 px);
    a half-pixel slip in the camera map would be 0.5 px, a wrong radius a bias of the area."""
    weights = part([0.0, x, y, 0.0, 0.0], mass_intensity=1.0, mass_radius=radius) / (1.0 - BACKGROUND)
    row, col = centroid(weights)
    expected_row, expected_col = FRONT_VIEW.world_to_pixel(x, y)
    position_tol, area_tol = DISK_TOLERANCES[radius]
    assert row == pytest.approx(expected_row, abs=position_tol)
    assert col == pytest.approx(expected_col, abs=position_tol)
    assert weights.sum() * PIXEL_AREA == pytest.approx(math.pi * radius**2, rel=area_tol)


@pytest.mark.parametrize("x_cart", [-1.2, -0.37, 0.0, 0.8, 1.2])
def test_cart_box_sits_on_the_rail_at_p_cart(x_cart: float) -> None:
    half_w, half_h = 0.15, 0.1
    weights = part(
        [x_cart, x_cart, -1.0, 0.0, 0.0], cart_intensity=1.0, cart_half_width=half_w, cart_half_height=half_h
    ) / (1.0 - BACKGROUND)
    row, col = centroid(weights)
    expected_row, expected_col = FRONT_VIEW.world_to_pixel(x_cart, 0.0)
    assert row == pytest.approx(expected_row, abs=1e-3) and col == pytest.approx(expected_col, abs=1e-3)
    assert expected_row == pytest.approx(35.5)  # the rail y = 0 is the boundary between rows 35 and 36
    assert weights.sum() * PIXEL_AREA == pytest.approx(4 * half_w * half_h, rel=1e-3)


def test_rail_is_a_full_width_line_at_y_zero() -> None:
    weights = part([0.0, 0.0, -1.0, 0.0, 0.0], rail_intensity=1.0, rail_half_width=0.025) / (1.0 - BACKGROUND)
    per_row = weights.sum(axis=1)
    assert set(np.nonzero(per_row > 1e-6)[0]) == {35, 36}
    np.testing.assert_allclose(weights[35], 0.5, atol=1e-6)  # half a pixel of a 1 px line on each side
    np.testing.assert_allclose(weights[36], 0.5, atol=1e-6)


@pytest.mark.parametrize("theta", [0.0, 0.6, 2.0, -2.8])
def test_pole_runs_from_the_cart_to_the_mass(theta: float) -> None:
    x_cart, length, radius = 0.2, 1.0, 0.04
    x_mass, y_mass = x_cart + length * math.sin(theta), -length * math.cos(theta)
    weights = part([x_cart, x_mass, y_mass, 0.0, 0.0], pole_intensity=1.0, pole_radius=radius) / (1.0 - BACKGROUND)
    row, col = centroid(weights)  # a capsule is symmetric about its segment's midpoint
    mid_row, mid_col = FRONT_VIEW.world_to_pixel(0.5 * (x_cart + x_mass), 0.5 * y_mass)
    assert row == pytest.approx(mid_row, abs=0.05) and col == pytest.approx(mid_col, abs=0.05)
    area = 2 * radius * length + math.pi * radius**2
    assert weights.sum() * PIXEL_AREA == pytest.approx(area, rel=0.05)


@pytest.mark.parametrize("bend", [0.15, -0.3])
def test_a_bent_pole_bows_sideways_by_its_bend_and_keeps_its_ends(bend: float) -> None:
    """The drawn pole's centroid is that of the capsules along the polyline through its parabola's points (a
    band of width 2r along it, plus half a disk at each end), pushed off the chord to the side the sign of the
    bend says (+: the chord turned by +90°, here towards +x for a hanging pole)."""
    x_cart, radius = 0.1, 0.03
    x_mass, y_mass = 0.1, -0.9  # hanging straight down: the chord is -y, +90° of it is +x
    weights = part([x_cart, x_mass, y_mass, 0.0, 0.0], pole_intensity=1.0, pole_radius=radius, pole_bend=bend)
    weights /= 1.0 - BACKGROUND
    s = np.linspace(0.0, 1.0, 5)
    points = np.stack([x_cart + 4 * s * (1 - s) * bend * 0.9, y_mass * s], axis=1)
    lengths = np.linalg.norm(np.diff(points, axis=0), axis=1)
    mids = 0.5 * (points[1:] + points[:-1])
    body, cap = 2 * radius * lengths, 0.5 * math.pi * radius**2
    expected = ((mids * body[:, None]).sum(axis=0) + cap * (points[0] + points[-1])) / (body.sum() + 2 * cap)
    row, col = centroid(weights)
    want_row, want_col = FRONT_VIEW.world_to_pixel(*expected)
    assert col == pytest.approx(want_col, abs=0.15) and row == pytest.approx(want_row, abs=0.15)
    assert (col - FRONT_VIEW.world_to_pixel(x_cart, 0.5 * y_mass)[1]) * np.sign(bend) > 1.0
    area = 2 * radius * lengths.sum() + math.pi * radius**2
    assert weights.sum() * PIXEL_AREA == pytest.approx(area, rel=0.06)


def test_front_distractor_hides_the_mass_and_a_hidden_one_changes_nothing() -> None:
    state = np.array([[0.0, 0.5, -0.8, 0.0, 0.0]])
    look = plain_appearance(mass_intensity=1.0, mass_radius=0.08)
    base = RENDERER.render(state, look)
    covered = {key: value.copy() for key, value in look.items()}
    covered["distractor_visible"][0] = [1.0, 0.0]
    covered["distractor_front"][0] = [1.0, 0.0]
    covered["distractor_x"][0, 0], covered["distractor_y"][0, 0] = 0.5, -0.8
    for key in ("distractor_half_width", "distractor_half_height", "distractor_corner"):
        covered[key][0, 0] = 0.3  # a disk of radius 0.3 m over the mass
    covered["distractor_intensity"][0, 0] = 0.5
    image = RENDERER.render(state, covered)[0, 0]
    row, col = (int(round(float(v))) for v in FRONT_VIEW.world_to_pixel(0.5, -0.8))
    assert image[row - 2 : row + 3, col - 2 : col + 3] == pytest.approx(0.5, abs=1e-6)
    behind = {key: value.copy() for key, value in covered.items()}
    behind["distractor_front"][0, 0] = 0.0
    assert RENDERER.render(state, behind)[0, 0][row, col] == pytest.approx(1.0, abs=1e-6)
    invisible = {key: value.copy() for key, value in covered.items()}
    invisible["distractor_visible"][0] = 0.0
    np.testing.assert_array_equal(RENDERER.render(state, invisible), base)


def test_noise_has_the_appearance_standard_deviation_and_is_fixed_by_it() -> None:
    state = np.zeros((4, 5))
    state[:, 2] = 5.0  # the mass out of view; the image is background + noise (pole clipped by the view)
    look = plain_appearance(4, background=0.5, noise_std=0.04)
    look["noise_tile"][:] = [0, 1, 1, 2]
    look["noise_shift"][:] = [[0, 0], [0, 0], [3, 7], [0, 0]]
    images = RENDERER.render(state, look)[:, 0].astype(np.float64)
    quiet = {key: value.copy() for key, value in look.items()}
    quiet["noise_std"][:] = 0.0
    noise = images - RENDERER.render(state, quiet)[:, 0]
    assert noise.std() == pytest.approx(0.04, rel=0.05)
    assert abs(noise.mean()) < 0.004
    # Shifting the tile moves the same noise; another tile is another (uncorrelated) pattern.
    np.testing.assert_allclose(np.roll(noise[1], (-3, -7), axis=(0, 1)), noise[2], atol=1e-6)
    assert abs(np.corrcoef(noise[0].ravel(), noise[3].ravel())[0, 1]) < 0.1


def test_appearance_has_every_key_with_one_row_per_frame_and_sensible_ranges() -> None:
    a = RENDERER.sample_appearance(np.random.default_rng(3), 2000)
    assert set(a) == set(APPEARANCE_KEYS)
    assert all(len(v) == 2000 for v in a.values())
    assert np.all(a["mass_intensity"] > a["background"] + 0.25), "the mass must stand out of the background"
    assert np.all(a["pole_radius"] <= 0.75 * a["mass_radius"] + 1e-7), "the mass must be wider than the pole"
    assert np.all(a["cart_half_height"] > a["rail_half_width"]), "the cart must show above the rail"
    bent = a["pole_bend"] != 0
    assert 0.25 < bent.mean() < 0.35 and np.all(np.abs(a["pole_bend"][bent]) >= 0.05 - 1e-7)
    assert np.all(np.abs(a["pole_bend"]) <= 0.35 + 1e-7) and 0.4 < (a["pole_bend"][bent] > 0).mean() < 0.6
    counts = a["distractor_visible"].sum(axis=1)
    assert set(np.unique(counts)) == {0.0, 1.0, 2.0}


def test_render_rejects_mismatched_inputs() -> None:
    look = RENDERER.sample_appearance(np.random.default_rng(0), 2)
    with pytest.raises(ValueError, match="rows"):
        RENDERER.render(np.zeros((3, 5)), look)
    with pytest.raises(ValueError, match="states"):
        RENDERER.render(np.zeros((2, 2)), look)
    del look["mass_radius"]
    with pytest.raises(ValueError, match="mass_radius"):
        RENDERER.render(np.zeros((2, 5)), look)


def test_world_to_pixel_matches_the_agreed_pixel_centres() -> None:
    cols, rows = np.arange(64), np.arange(64)
    x = -1.6 + (cols + 0.5) * 0.05
    y = 1.8 - (rows + 0.5) * 0.05
    r, c = FRONT_VIEW.world_to_pixel(x, y)
    np.testing.assert_allclose(c, cols, atol=1e-9)
    np.testing.assert_allclose(r, rows, atol=1e-9)
    np.testing.assert_allclose(FRONT_VIEW.column_centres(), x)
    np.testing.assert_allclose(FRONT_VIEW.row_centres(), y)
