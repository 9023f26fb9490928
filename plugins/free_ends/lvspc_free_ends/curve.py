"""The curve a rope of a given length hangs in between its two ends: a catenary, straight once taut.

Why a catenary and not a parabola: it is the shape a hanging chain takes (the env's rope is a chain of
capsules), its arc length and its inverse have closed forms, so the points come out evenly spaced along the
rope, and it stays exact at any slack (a parabola of the right length is close only while the rope is near
taut, and its arc length has to be inverted numerically anyway).

In the vertical plane through the ends, with x along the horizontal from the left end (0) to the right one
(h) and y up: ``y(x) = a·cosh((x − x₀)/a) + c``. Its length between the ends is L when ξ = h/(2a) solves
``sinh ξ / ξ = √(L² − v²) / h`` (v: the right end's height above the left's), and then
``x₀ = h/2 − a·artanh(v/L)``. All in float64, written in the forms that stay finite as the rope goes taut
(a → ∞) or the ends come above one another (a → 0).
"""

from __future__ import annotations

import torch

#: Newton steps on sinh ξ − r ξ = 0: from the starts below, 6 reach float64 round-off for r from 1 + 1e-12 to 1e7.
NEWTON_STEPS = 30
#: Ends at least this fraction of the length apart are drawn straight (the catenary's a is ~6,000·h there).
TAUT = 1.0 - 1e-9
#: Horizontal distances below this (m) count as this: the rope hangs doubled below ends above one another.
MIN_HORIZONTAL = 1e-6


def catenary_xi(ratio: torch.Tensor) -> torch.Tensor:
    """ξ ≥ 0 with ``sinh ξ / ξ = ratio`` (``ratio`` ≥ 1, clamped there), by Newton's method.

    ``f(ξ) = sinh ξ − r ξ`` is convex for ξ > 0. Below r = 3 the start √(6(r − 1)) lies right of the root
    (sinh ξ / ξ ≥ 1 + ξ²/6), so the steps fall monotonically onto it; above, ln 2r + ln ln 2r lies where f' > 0,
    and the first step lands right of the root.
    """
    r = ratio.clamp_min(1.0)
    log_2r = torch.log(2.0 * r)
    xi = torch.where(r < 3.0, torch.sqrt(6.0 * (r - 1.0)), log_2r + torch.log(log_2r))
    for _ in range(NEWTON_STEPS):
        slope = torch.cosh(xi) - r
        step = (torch.sinh(xi) - r * xi) / torch.where(slope > 0.0, slope, torch.ones_like(slope))
        xi = torch.where(slope > 0.0, xi - step, xi)
    return xi


def hanging_curve(left: torch.Tensor, right: torch.Tensor, length: float, samples: int) -> torch.Tensor:
    """``samples`` points ``float64 [B, samples, 3]`` evenly spaced along a rope of ``length`` hanging from
    ``left`` to ``right`` (``[B, 3]``, world frame, y up): a catenary, or the straight segment between the
    ends where they are ``length`` or more apart. The first point is ``left``, the last ``right``."""
    left, right = left.to(torch.float64), right.to(torch.float64)
    chord = right - left
    rise = chord[:, 1]  # v
    flat = chord * torch.tensor([1.0, 0.0, 1.0], dtype=torch.float64)
    horizontal = torch.linalg.vector_norm(flat, dim=-1)  # h
    along = torch.where(
        (horizontal > MIN_HORIZONTAL)[:, None],
        flat / horizontal.clamp_min(MIN_HORIZONTAL)[:, None],
        torch.tensor([1.0, 0.0, 0.0], dtype=torch.float64).expand_as(flat),
    )
    h = horizontal.clamp_min(MIN_HORIZONTAL)
    v = rise.clamp(-TAUT * length, TAUT * length)  # only taut rows reach the clamp, and they are drawn straight
    xi = catenary_xi(torch.sqrt(length**2 - v**2) / h)
    a = h / (2.0 * xi.clamp_min(1e-300))
    u0 = xi - torch.atanh(v / length)  # x₀ / a
    s = torch.linspace(0.0, length, samples, dtype=torch.float64)[None, :]  # arc length from the left end
    w = u0[:, None] + torch.asinh(s / a[:, None] - torch.sinh(u0)[:, None])  # x / a
    x = a[:, None] * w
    y = 2.0 * a[:, None] * torch.sinh(0.5 * w - u0[:, None]) * torch.sinh(0.5 * w)  # a·cosh(w − u0) − a·cosh(u0)
    hanging = left[:, None] + x[..., None] * along[:, None] + y[..., None] * torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64)
    fraction = torch.linspace(0.0, 1.0, samples, dtype=torch.float64)[None, :, None]
    straight = left[:, None] + fraction * chord[:, None]
    taut = torch.linalg.vector_norm(chord, dim=-1) >= TAUT * length
    return torch.where(taut[:, None, None], straight, hanging)
