"""The hanging curve is a rope of the given length through the two ends: its length, its ends, its sag (against a
root found independently with scipy), and straight once the ends are a rope's length apart."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy.optimize import brentq

from lvspc_free_ends.curve import MIN_HORIZONTAL, hanging_curve

LENGTH = 0.5


def polyline_length(points: torch.Tensor) -> torch.Tensor:
    return torch.linalg.vector_norm(points[:, 1:] - points[:, :-1], dim=-1).sum(-1)


def random_ends(seed: int, count: int, low: float, high: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Ends ``low``–``high`` rope lengths apart in random directions, vertical chords included."""
    rng = np.random.default_rng(seed)
    left = rng.uniform(-0.2, 0.3, size=(count, 3))
    direction = rng.normal(size=(count, 3))
    direction[:4] = [[0.0, 1.0, 0.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.3, 0.9, 0.0]]
    direction /= np.linalg.norm(direction, axis=1, keepdims=True)
    right = left + LENGTH * rng.uniform(low, high, size=(count, 1)) * direction
    return torch.from_numpy(left), torch.from_numpy(right)


def test_a_slack_rope_is_as_long_as_the_rope_and_ends_at_the_states_ends() -> None:
    left, right = random_ends(0, 500, 0.02, 0.999)
    curve = hanging_curve(left, right, LENGTH, 4001)
    np.testing.assert_allclose(polyline_length(curve).numpy(), LENGTH, atol=1e-3)
    np.testing.assert_allclose(curve[:, 0].numpy(), left.numpy(), atol=1e-9)
    # ends exactly above one another are taken MIN_HORIZONTAL apart (the doubled rope needs a plane to hang in)
    vertical = torch.linalg.vector_norm((right - left)[:, [0, 2]], dim=-1) < MIN_HORIZONTAL
    assert int(vertical.sum()) == 2
    np.testing.assert_allclose(curve[~vertical, -1].numpy(), right[~vertical].numpy(), atol=1e-9)
    np.testing.assert_allclose(curve[vertical, -1].numpy(), right[vertical].numpy(), atol=MIN_HORIZONTAL)
    # evenly spaced along the rope: 12 chords of a 12-capsule rope are each a twelfth of it, near enough
    coarse = hanging_curve(left, right, LENGTH, 13)
    chords = torch.linalg.vector_norm(coarse[:, 1:] - coarse[:, :-1], dim=-1)
    assert float((chords.max(-1).values - LENGTH / 12).max()) < 1e-9  # a chord is never longer than its arc
    assert float(chords.sum(-1).min()) > 0.9 * LENGTH


def test_a_rope_between_level_ends_sags_as_the_catenary_solved_independently() -> None:
    """Level ends h apart: 2a·sinh(h/2a) = L gives a, the sag is a(cosh(h/2a) − 1), at the middle."""
    for span in (0.2, 0.3, 0.4, 0.49):
        a = brentq(lambda a: 2.0 * a * np.sinh(span / (2.0 * a)) - LENGTH, 1e-3, 1e3, xtol=1e-14)
        sag = a * (np.cosh(span / (2.0 * a)) - 1.0)
        left, right = torch.tensor([[-span / 2, 0.3, 0.1]]), torch.tensor([[span / 2, 0.3, 0.1]])
        curve = hanging_curve(left, right, LENGTH, 2001)[0]
        middle = curve[1000].numpy()
        np.testing.assert_allclose(middle, [0.0, 0.3 - sag, 0.1], atol=1e-7)
        assert float(curve[:, 1].min()) == pytest.approx(0.3 - sag, abs=1e-7)


def test_the_rope_hangs_below_the_segment_between_its_ends() -> None:
    left, right = random_ends(1, 200, 0.3, 0.99)
    curve = hanging_curve(left, right, LENGTH, 101)
    fraction = torch.linspace(0.0, 1.0, 101, dtype=torch.float64)[None, :]
    chord_height = left[:, 1:2] + fraction * (right - left)[:, 1:2]
    below = curve[:, 1:-1, 1] - chord_height[:, 1:-1]
    assert float(below.max()) < 1e-12  # never above the chord
    assert float(below.min(-1).values.max()) < -1e-3  # and clearly below it somewhere on every rope


@pytest.mark.parametrize("extension", [1.0, 1.2])
def test_a_rope_at_full_extension_is_straight(extension: float) -> None:
    left, right = random_ends(2, 100, extension, extension)
    curve = hanging_curve(left, right, LENGTH, 13)
    fraction = torch.linspace(0.0, 1.0, 13, dtype=torch.float64)[None, :, None]
    np.testing.assert_allclose(curve.numpy(), (left[:, None] + fraction * (right - left)[:, None]).numpy(), atol=1e-12)


def test_the_curve_goes_straight_continuously() -> None:
    """Just short of full extension the catenary is already within 5 mm of the straight segment (it sags 3 mm there)."""
    left, right = random_ends(3, 100, 0.9999, 0.9999)
    curve = hanging_curve(left, right, LENGTH, 13)
    fraction = torch.linspace(0.0, 1.0, 13, dtype=torch.float64)[None, :, None]
    straight = left[:, None] + fraction * (right - left)[:, None]
    assert float(torch.linalg.vector_norm(curve - straight, dim=-1).max()) < 5e-3
    assert not bool(torch.isnan(curve).any())
