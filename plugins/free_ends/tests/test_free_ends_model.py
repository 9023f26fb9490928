"""The free ends move by exactly the commanded displacements, are pulled in as the rope env pulls its gripper
targets when commanded farther apart than the rope's length, and are sampled from well slack to taut."""

from __future__ import annotations

import numpy as np
import torch

from lvspc_core.symbolic import SymbolicDynamics
from lvspc_free_ends import FREE_ENDS_MODEL
from lvspc_rigid_link import MAX_STEP
from lvspc_rope import geometry

LENGTH = geometry.ROPE_LENGTH


def env_limit(left: np.ndarray, right: np.ndarray) -> np.ndarray:
    """The rope env's rule for its gripper targets (``RopeEnv._limit_targets``), written out again here."""
    d = right - left
    dist = np.linalg.norm(d)
    if dist > geometry.MAX_GRIPPER_DISTANCE:
        mid = 0.5 * (left + right)
        d = d * geometry.MAX_GRIPPER_DISTANCE / dist
        left, right = mid - 0.5 * d, mid + 0.5 * d
    return np.concatenate([left, right])


def step(z: np.ndarray, u: np.ndarray) -> np.ndarray:
    dyn = SymbolicDynamics.from_model(FREE_ENDS_MODEL)
    with torch.no_grad():
        return dyn(torch.from_numpy(z), torch.from_numpy(u), torch.zeros(0, dtype=torch.float64)).numpy()


def test_slack_ends_move_by_exactly_the_commanded_displacements() -> None:
    rng = np.random.default_rng(0)
    z = FREE_ENDS_MODEL.sample_states(rng, 400)
    z[:, 3:] = z[:, :3] + 0.6 * (z[:, 3:] - z[:, :3])  # at most 60 % of the rope apart: a step cannot pull it taut
    u = rng.uniform(-MAX_STEP, MAX_STEP, size=(400, 6))
    np.testing.assert_array_equal(step(z, u), z + u)


def test_ends_commanded_apart_are_pulled_in_as_the_env_pulls_its_targets() -> None:
    rng = np.random.default_rng(1)
    z = FREE_ENDS_MODEL.sample_states(rng, 300)
    u = rng.uniform(-MAX_STEP, MAX_STEP, size=(300, 6))
    u[:100, :3] -= 0.5 * (z[:100, 3:] - z[:100, :3])  # pulled apart along the rope to twice their distance
    u[:100, 3:] += 0.5 * (z[:100, 3:] - z[:100, :3])
    expected = np.stack([env_limit(q[:3], q[3:]) for q in z + u])
    got = step(z, u)
    np.testing.assert_allclose(got, expected, atol=1e-12)
    spans = np.linalg.norm(got[:, 3:] - got[:, :3], axis=1)
    assert spans.max() <= LENGTH + 1e-12
    assert (spans > LENGTH - 1e-12).sum() >= 100  # the pulled-apart ones end at the rope's length


def test_the_torch_and_casadi_forms_agree_on_the_clamp() -> None:
    """The pulled-in branch through casadi.Function too (the form system identification would use)."""
    z = np.array([-0.24, 0.3, 0.0, 0.24, 0.3, 0.0])
    u = np.array([-0.03, 0.0, 0.0, 0.03, 0.01, 0.0])
    via_casadi = np.asarray(SymbolicDynamics.from_model(FREE_ENDS_MODEL).function(z, u, np.zeros(0))).reshape(6)
    np.testing.assert_allclose(via_casadi, env_limit(z[:3] + u[:3], z[3:] + u[3:]), atol=1e-12)
    np.testing.assert_allclose(step(z[None], u[None])[0], via_casadi, atol=1e-12)


def test_states_spread_from_well_slack_to_taut_over_the_workspace() -> None:
    z = FREE_ENDS_MODEL.sample_states(np.random.default_rng(2), 5000)
    spans = np.linalg.norm(z[:, 3:] - z[:, :3], axis=1) / LENGTH
    assert spans.min() >= 0.5 - 1e-12 and spans.max() <= 1.0 + 1e-12
    assert np.quantile(spans, 0.1) < 0.6 and np.quantile(spans, 0.9) > 0.9
    centre = 0.5 * (z[:, :3] + z[:, 3:])
    assert (centre >= np.array([-0.10, 0.06, -0.12]) - 1e-12).all() and (centre <= np.array([0.10, 0.42, 0.32]) + 1e-12).all()
    same = FREE_ENDS_MODEL.sample_states(np.random.default_rng(2), 5000)
    np.testing.assert_array_equal(z, same)


def test_rollout_inputs_are_random_bounded_displacements() -> None:
    z0, u = FREE_ENDS_MODEL.sample_rollout_inputs(np.random.default_rng(3), 50, 20)
    assert z0.shape == (50, 6) and u.shape == (50, 20, 6)
    assert np.abs(u).max() <= MAX_STEP and np.abs(u).max() > 0.9 * MAX_STEP
