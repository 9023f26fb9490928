"""The rigid link keeps its length exactly, moves its midpoint by the mean displacement, and agrees in CasADi
and torch (checked against the closed-form projection written in numpy)."""

from __future__ import annotations

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from lvspc_core.symbolic import SymbolicDynamics
from lvspc_rigid_link.model import MAX_STEP, RIGID_LINK_MODEL

DYN = SymbolicDynamics.from_model(RIGID_LINK_MODEL)
NO_RHO = torch.zeros(0, dtype=torch.float64)

positions = arrays(np.float64, (6,), elements=st.floats(-0.6, 0.6))
steps = arrays(np.float64, (6,), elements=st.floats(-MAX_STEP, MAX_STEP))


def projected(z: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Reference: proposed ends, then both moved along their line to the old distance about their midpoint."""
    length = np.linalg.norm(z[3:] - z[:3])
    q_left, q_right = z[:3] + u[:3], z[3:] + u[3:]
    mid, span = 0.5 * (q_left + q_right), q_right - q_left
    unit = span / np.linalg.norm(span)
    return np.concatenate([mid - 0.5 * length * unit, mid + 0.5 * length * unit])


@settings(max_examples=60, deadline=None)
@given(positions, steps)
def test_distance_is_preserved_and_matches_the_projection(z: np.ndarray, u: np.ndarray) -> None:
    if np.linalg.norm(z[3:] - z[:3]) < 0.05 or np.linalg.norm(z[3:] + u[3:] - z[:3] - u[:3]) < 0.01:
        return  # the projection is only defined for links that are not (nearly) zero length
    out = DYN(torch.tensor(z), torch.tensor(u), NO_RHO).numpy()
    np.testing.assert_allclose(np.linalg.norm(out[3:] - out[:3]), np.linalg.norm(z[3:] - z[:3]), rtol=1e-12)
    np.testing.assert_allclose(out, projected(z, u), atol=1e-12)
    np.testing.assert_allclose(0.5 * (out[:3] + out[3:]), 0.5 * (z[:3] + z[3:]) + 0.5 * (u[:3] + u[3:]), atol=1e-12)
    casadi_out = np.asarray(DYN.function(z, u, np.zeros(0))).reshape(-1)
    np.testing.assert_allclose(casadi_out, out, atol=1e-12)


def test_equal_displacements_translate_the_link() -> None:
    z = np.array([-0.22, 0.3, 0.2, 0.23, 0.28, 0.25])
    u = np.array([0.01, -0.02, 0.03, 0.01, -0.02, 0.03])
    out = DYN(torch.tensor(z), torch.tensor(u), NO_RHO).numpy()
    np.testing.assert_allclose(out, z + u, atol=1e-14)


def test_pulling_apart_rotates_or_holds_instead_of_stretching() -> None:
    """Opposite displacements along the link do nothing; across it they turn it about its midpoint."""
    z = np.array([-0.25, 0.3, 0.0, 0.25, 0.3, 0.0])
    apart = DYN(torch.tensor(z), torch.tensor([-0.03, 0, 0, 0.03, 0, 0.0]), NO_RHO).numpy()
    np.testing.assert_allclose(apart, z, atol=1e-14)
    turn = DYN(torch.tensor(z), torch.tensor([0, 0, -0.03, 0, 0, 0.03]), NO_RHO).numpy()
    angle = np.arctan2(turn[5] - turn[2], turn[3] - turn[0])
    np.testing.assert_allclose(angle, np.arctan2(0.06, 0.5), atol=1e-12)
    np.testing.assert_allclose(0.5 * (turn[:3] + turn[3:]), [0, 0.3, 0], atol=1e-14)


def test_zero_length_link_stays_finite() -> None:
    z = torch.zeros(6, dtype=torch.float64, requires_grad=True)
    out = DYN(z, torch.zeros(6, dtype=torch.float64), NO_RHO)
    out.sum().backward()
    assert torch.isfinite(out).all() and torch.isfinite(z.grad).all()


def test_sampled_states_are_links_of_the_rope_task() -> None:
    z = RIGID_LINK_MODEL.sample_states(np.random.default_rng(3), 500)
    length = np.linalg.norm(z[:, 3:] - z[:, :3], axis=1)
    assert length.min() >= 0.40 - 1e-12 and length.max() <= 0.50 + 1e-12
    assert np.all(z[:, 3] > z[:, 0]), "the left gripper is left of the right one"
    assert RIGID_LINK_MODEL.parameter_dim == 0 and RIGID_LINK_MODEL.observation_dim == 6
