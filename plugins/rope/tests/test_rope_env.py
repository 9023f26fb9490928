"""The PyBullet rope env: its camera, inverse kinematics tracking, rope events and the fixed test starts.

One env per module (PyBullet set-up is the slow part); every test resets it to the task it needs.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pybullet as pb
import pytest
import torch

from lvspc_rope import geometry
from lvspc_rope.camera import Camera
from lvspc_rope.cost import RopeRigidLinkCost
from lvspc_rope.env import IIWA_TORQUE_LIMITS, RopeEnv, make_task

#: The same world point and expected pixel as plugins/rigid_link/tests/test_rigid_link_renderer.py:
#: straight-down pinhole at height 1.25, 40° vertical FOV, image up = −z, 64×64.
POINT = np.array([0.2, 0.1, 0.15])
EXPECTED_ROW_COL_64 = (
    (1.0 + 0.1 / (1.15 * np.tan(np.deg2rad(20.0)))) * 32.0,
    (1.0 + 0.2 / (1.15 * np.tan(np.deg2rad(20.0)))) * 32.0,
)


@pytest.fixture(scope="module")
def env() -> Iterator[RopeEnv]:
    e = RopeEnv(64)
    yield e
    e.close()


def test_camera_matrices_are_pybullets() -> None:
    cam = Camera(64, 64)
    view = pb.computeViewMatrix(cam.eye, cam.target, cam.up)
    proj = pb.computeProjectionMatrixFOV(cam.fov_deg, 1.0, cam.near, cam.far)
    np.testing.assert_allclose(cam.view_matrix(), view, atol=1e-6)
    np.testing.assert_allclose(cam.projection_matrix(), proj, atol=1e-6)
    np.testing.assert_allclose(cam.project(POINT)[:2], EXPECTED_ROW_COL_64, atol=1e-9)
    np.testing.assert_allclose(cam.project(POINT)[2], 1.15, atol=1e-12)


def test_a_known_point_is_drawn_where_it_projects(env: RopeEnv) -> None:
    env.reset(options={"task": env.test_tasks()[0]})
    c = env._client
    vis = pb.createVisualShape(pb.GEOM_SPHERE, radius=0.015, rgbaColor=(0.0, 1.0, 0.0, 1.0), physicsClientId=c)
    pb.createMultiBody(0.0, -1, vis, basePosition=POINT.tolist(), physicsClientId=c)
    image = env._render()
    green = (image[1] > 0.6) & (image[0] < 0.3) & (image[2] < 0.3)
    rows, cols = np.nonzero(green)
    assert green.sum() >= 4
    np.testing.assert_allclose((rows.mean() + 0.5, cols.mean() + 0.5), EXPECTED_ROW_COL_64, atol=0.75)
    # depth at the sphere's top: 1.25 − (0.1 + 0.015) metres, normalised over [near, far] = [0.5, 1.5]
    top = image[3, int(EXPECTED_ROW_COL_64[0]), int(EXPECTED_ROW_COL_64[1])]
    np.testing.assert_allclose(top, 1.25 - 0.115 - 0.5, atol=0.01)
    np.testing.assert_allclose(image[3, 1, 1], 0.75, atol=0.01)  # the table at 1.25 m


def test_ik_tracks_commanded_displacements(env: RopeEnv) -> None:
    _, info = env.reset(options={"task": env.test_tasks()[1]})
    start = info["gripper_positions"].copy()
    np.testing.assert_allclose(start, env.test_tasks()[1]["start_left"] + env.test_tasks()[1]["start_right"], atol=5e-3)
    move = np.array([0.02, -0.02, -0.01, -0.01, -0.02, -0.01])
    for _ in range(4):
        env.step(move)
    for _ in range(3):
        _, _, _, _, info = env.step(np.zeros(6))
    np.testing.assert_allclose(info["gripper_positions"], start + 4 * move, atol=5e-3)


def test_goal_reached_when_the_rope_hangs_in_the_gap(env: RopeEnv) -> None:
    goal = np.asarray(geometry.GOAL)
    task = make_task(goal + [-0.245, 0.04, 0.0], goal + [0.245, 0.04, 0.0])
    obs, info = env.reset(options={"task": task})
    assert info["goal_reached"] and info["events"]["goal_reached"]
    assert np.linalg.norm(info["rope_centre"] - goal) <= geometry.GOAL_RADIUS
    assert info["env_cost"] < geometry.GOAL_RADIUS + 0.02
    _, reward, terminated, truncated, info = env.step(np.zeros(6))
    assert terminated and not truncated and reward == -info["env_cost"]


def test_rope_over_a_protrusion_snags(env: RopeEnv) -> None:
    protrusion = next(b for b in geometry.OBSTACLES if b.name == "front_protrusion")
    z = protrusion.centre[2]
    _, info = env.reset(options={"task": make_task(np.array([-0.24, 0.25, z]), np.array([0.24, 0.25, z]))})
    assert info["events"]["snagged"] and info["events"]["obstacle_contact"] and info["contacts"] > 0
    assert any(name == "front_protrusion" for _, name in info["snag_contacts"])
    assert not info["failed"] and info["failure_reason"] is None


def test_rope_clear_of_everything_has_no_contact(env: RopeEnv) -> None:
    _, info = env.reset(options={"task": env.test_tasks()[0]})
    assert info["contacts"] == 0 and not info["events"]["snagged"] and not info["goal_reached"]
    nodes = info["true_state"][6:].reshape(-1, 3)
    assert nodes.shape == (geometry.ROPE_SEGMENTS + 1, 3)
    length = np.linalg.norm(np.diff(nodes, axis=0), axis=1).sum()
    assert abs(length - geometry.ROPE_LENGTH) < 0.03 * geometry.ROPE_LENGTH  # the chain stretches by at most 3 %


def test_grippers_never_pull_the_rope_longer_than_itself(env: RopeEnv) -> None:
    env.reset(options={"task": env.test_tasks()[2]})
    for _ in range(5):
        _, _, _, _, info = env.step(np.array([-0.03, 0, 0, 0.03, 0, 0]))
    g = info["gripper_positions"]
    assert np.linalg.norm(g[3:] - g[:3]) <= geometry.MAX_GRIPPER_DISTANCE + 5e-3


def test_test_starts_are_fixed_and_spread() -> None:
    starts = geometry.test_starts(10)
    again = geometry.test_starts(10)
    assert all(np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1]) for a, b in zip(starts, again))
    centres = np.array([0.5 * (left + right) for left, right in starts])
    assert np.ptp(centres, axis=0).min() > 0.02
    ratio = np.array([np.linalg.norm(r - l) for l, r in starts]) / geometry.ROPE_LENGTH
    assert np.all((ratio >= 0.93 - 1e-9) & (ratio <= 0.99 + 1e-9))


def test_slack_starts_keep_the_default_centres_at_their_own_distance() -> None:
    taut, slack = geometry.test_starts(10), geometry.test_starts(10, (0.6, 0.8))
    for (left, right), (s_left, s_right) in zip(taut, slack):
        np.testing.assert_allclose(0.5 * (s_left + s_right), 0.5 * (left + right), atol=1e-12)
    ratio = np.array([np.linalg.norm(r - l) for l, r in slack]) / geometry.ROPE_LENGTH
    assert np.all((ratio >= 0.6 - 1e-9) & (ratio <= 0.8 + 1e-9)) and np.ptp(ratio) > 0.05


def test_a_slack_start_sags_as_its_catenary_says(env: RopeEnv) -> None:
    left, right = geometry.test_starts(10, (0.8, 0.8))[0]
    _, info = env.reset(options={"task": make_task(left, right)})
    chord = np.linalg.norm(right - left)
    # a shallow parabola of arc length L over chord c sags sqrt(3c(L − c)/8): 12.2 cm at c = 0.8 L
    expected = np.sqrt(3.0 * chord * (geometry.ROPE_LENGTH - chord) / 8.0)
    sag = 0.5 * (left + right)[1] - info["rope_centre"][1]
    assert abs(sag - expected) < 0.2 * expected


@pytest.mark.parametrize("taut", [(0.9, 0.8), (0.0, 0.5), (0.9, 1.1)])
def test_a_taut_range_that_is_no_range_of_fractions_is_refused(taut: tuple[float, float]) -> None:
    with pytest.raises(ValueError, match="taut=.*fractions of the rope's length"):
        RopeEnv(64, taut=taut)


def test_the_default_obstacles_are_the_task_layout() -> None:
    assert geometry.OBSTACLES == (
        geometry.Box("front_block", (0.0, 0.10, 0.10), (0.12, 0.10, 0.06)),
        geometry.Box("back_block", (0.0, 0.10, -0.10), (0.12, 0.10, 0.06)),
        geometry.Box("front_protrusion", (-0.06, 0.18, 0.03), (0.02, 0.02, 0.01), snag=True),
        geometry.Box("back_protrusion", (0.06, 0.18, -0.03), (0.02, 0.02, 0.01), snag=True),
    )
    assert "obstacles" not in RopeEnv(64).test_tasks()[0]  # the registered env's tasks stay as they were


def test_deeper_protrusions_catch_a_rope_the_task_layout_lets_pass(env: RopeEnv) -> None:
    # a rope along x at z = 8 mm spans z in [-2, 18] mm: clear of the 2 cm protrusions (from z = ±20 mm),
    # on the 3 cm ones (from ±10 mm)
    deep = RopeEnv(64, obstacles=geometry.obstacles(protrusion_depth=0.03))
    try:
        left, right = np.array([-0.24, 0.25, 0.008]), np.array([0.24, 0.25, 0.008])
        _, info = env.reset(options={"task": make_task(left, right)})
        assert not info["events"]["snagged"]
        _, info = deep.reset(options={"task": make_task(left, right, obstacles=deep.obstacles)})
        assert info["events"]["snagged"] and {name for _, name in info["snag_contacts"]} == {"front_protrusion"}
        assert geometry.task_obstacles(info["task"]) == deep.obstacles  # the task names what the env built
        with pytest.raises(ValueError, match="obstacles are not the ones this env built"):
            deep.reset(options={"task": make_task(left, right)})
    finally:
        deep.close()


def test_info_reports_the_gripper_targets(env: RopeEnv) -> None:
    task = env.test_tasks()[3]
    env.reset(options={"task": task})
    move = np.array([0.01, -0.02, 0.0, -0.01, -0.02, 0.01])
    for _ in range(2):
        _, _, _, _, info = env.step(move)
    np.testing.assert_allclose(info["gripper_targets"], np.array(task["start_left"] + task["start_right"]) + 2 * move, atol=1e-9)


def test_the_armless_view_hides_the_arms_and_nothing_else(env: RopeEnv) -> None:
    armless = RopeEnv(64, show_arms=False)
    try:
        task = env.test_tasks()[0]
        seen, _ = env.reset(options={"task": task})
        hidden, info = armless.reset(options={"task": task})
        np.testing.assert_allclose(info["gripper_positions"], env.gripper_positions(), atol=1e-9)  # same physics
        rgb_seen, rgb_hidden = seen[:3].transpose(1, 2, 0), hidden[:3].transpose(1, 2, 0)
        arm = np.abs(rgb_seen - np.array([1.0, 0.42, 0.04])).max(axis=-1) < 0.25  # the KUKA's orange links
        assert arm.sum() > 50 and not (np.abs(rgb_hidden - np.array([1.0, 0.42, 0.04])).max(axis=-1) < 0.25).any()
        changed = np.abs(hidden - seen).max(axis=0) > 0.02
        assert changed[arm].all() and (hidden[3][changed] >= seen[3][changed] - 1e-6).all()  # farther: the table shows
    finally:
        armless.close()


def test_the_real_iiwa_torque_limits_still_track_the_grippers() -> None:
    weaker = RopeEnv(64, joint_forces=IIWA_TORQUE_LIMITS)
    try:
        task = weaker.test_tasks()[1]
        weaker.reset(options={"task": task})
        move = np.array([0.02, -0.02, -0.01, -0.01, -0.02, -0.01])
        for _ in range(4):
            _, _, _, _, info = weaker.step(move)
        for _ in range(3):
            _, _, _, _, info = weaker.step(np.zeros(6))
        np.testing.assert_allclose(info["gripper_positions"], info["gripper_targets"], atol=5e-3)
    finally:
        weaker.close()
    with pytest.raises(ValueError, match="joint_forces=.*7 positive force limits"):
        RopeEnv(64, joint_forces=(100.0,) * 6)


@pytest.mark.parametrize("kwargs", [{"protrusion_depth": 0.04}, {"protrusion_depth": 0.0}, {"protrusion_x": 0.11}, {"protrusion_length": 0.0}])
def test_protrusions_off_their_faces_are_refused(kwargs: dict[str, float]) -> None:
    with pytest.raises(ValueError, match="protrusion"):
        geometry.obstacles(**kwargs)


def test_a_deeper_goal_is_what_the_tasks_the_field_and_the_cost_aim_at() -> None:
    goal, radius = (0.0, 0.06, 0.0), 0.03
    deep = RopeEnv(64, goal=goal, goal_radius=radius)
    try:
        task = deep.test_tasks()[0]
        assert task["goal"] == list(goal) and task["goal_radius"] == radius
        assert deep.field(np.asarray(goal)) == 0.0 and deep.field(np.asarray(geometry.GOAL)) > 0.02
        cost = RopeRigidLinkCost(task, torch.device("cpu"), torch.float64)
        np.testing.assert_allclose(cost.goal.numpy(), goal)
        centre = torch.tensor([0.0, 0.06, 0.0], dtype=torch.float64)
        np.testing.assert_allclose(float(cost.field(centre)), 0.0, atol=1e-12)
        # the registered task (goal 0.09 high) is not this env's
        with pytest.raises(ValueError, match="goal .* is not this env's"):
            deep.reset(options={"task": task | {"goal": list(geometry.GOAL)}})
    finally:
        deep.close()
    with pytest.raises(ValueError, match="inside the workspace"):
        RopeEnv(64, goal=(0.0, 0.0, 0.0))
