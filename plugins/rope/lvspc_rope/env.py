"""Two KUKA iiwa arms holding the ends of a rope over a narrow gap, in PyBullet (DIRECT, TinyRenderer).

The world frame is lvspc's (x right, y up): PyBullet runs with gravity along −y and the arms' z-up URDF
bases rotated onto +y, so every position the env reports or receives is already in the frame the rigid-link
model and the cost use. The rope is a chain of capsules joined by point-to-point constraints (FIELD-NOTES:
stable and ~5 ms per control step; soft bodies were 30–60× slower and exploded), its ends constrained to the
grippers. Actions are gripper displacements [Δp_L, Δp_R]; each arm follows its gripper target through
PyBullet's damped-least-squares (Jacobian) inverse kinematics and position-controlled joints, so joint
motion is smooth. Every reset rebuilds the simulation from scratch, which makes episodes reproducible.

Episode rules (what the runner and the metrics rely on):

* ``terminated`` when the rope's centre comes within the goal radius of the goal, by default ``GOAL_RADIUS``
  of the gap centre (the paper's episodes end when the goal is reached);
* ``truncated`` after ``max_steps`` (default 75 = 7.5 s; the test starts' link centres are 0.39–0.48 m
  of path from the goal, 13–16 steps at full speed, so the limit leaves a 5× margin for detours around the protrusions);
* nothing counts as a failure: a snag (rope touching a protrusion) is an *event* reported every step, not a
  terminal one, because the paper's rope metric is success within the time limit and a snagged rope can
  still be freed. Metrics can attribute an unsuccessful episode to snagging through ``events["snagged"]``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import pybullet as pb
import pybullet_data

from lvspc_core.contracts.specs import ImageSpec
from lvspc_rigid_link import geometry as scene
from lvspc_rope import geometry
from lvspc_rope.camera import Camera
from lvspc_rope.distance_field import rope_distance_field

PHYSICS_HZ = 240
CONTROL_DT = 0.1
SUBSTEPS = round(PHYSICS_HZ * CONTROL_DT)
SOLVER_ITERATIONS = 50
MAX_STEPS = geometry.MAX_STEPS
SETTLE_SUBSTEPS = 96  # 0.4 s for the rope to hang after it is built

ARM_URDF = "kuka_iiwa/model.urdf"
ARM_JOINTS = 7
EE_LINK = 6
TOOL_OFFSET = 0.05  # the rope is held this far beyond the flange, along the flange's axis
POSITION_GAIN = 0.3  # FIELD-NOTES: 0.05 was sluggish, 0.3 tracked well
JOINT_FORCE = 300.0
#: The real LBR iiwa 7 R800's maximum joint torques (N·m, joints 1-7, KUKA's data sheet), below the default's 300
#: on every joint: to ask whether a caught rope holds the real arm back (it does not: docs/results/rope.md,
#: *What makes a snag hold*).
IIWA_TORQUE_LIMITS: tuple[float, ...] = (176.0, 176.0, 110.0, 110.0, 110.0, 40.0, 40.0)
#: Arm bases on the table, left and right of the gap, facing each other (world frame).
ARM_BASES: tuple[tuple[float, float, float], tuple[float, float, float]] = ((-0.75, 0.0, 0.05), (0.75, 0.0, 0.05))
#: URDF z-up → world y-up: a rotation of −90° about x, then a yaw so the arms face the gap.
_Z_TO_Y = (-math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
#: Flange pointing down (its z axis along world −y): a rotation of +90° about x.
EE_DOWN = (math.sqrt(0.5), 0.0, 0.0, math.sqrt(0.5))
REST_POSE = (0.0, 0.6, 0.0, -1.5, 0.0, 1.0, 0.0)

ROPE_MASS = 0.02  # kg per segment
#: RGBA of the scene: the colours the rigid-link renderer draws near, opaque.
ROPE_COLOUR = (*scene.ROPE_COLOUR, 1.0)
OBSTACLE_COLOUR = (*scene.OBSTACLE_COLOUR, 1.0)
TABLE_COLOUR = (*scene.TABLE_COLOUR, 1.0)


@dataclass(frozen=True)
class StepTimings:
    """Seconds spent in the last step's stages, for ``python -m benchmarks.rope_timings`` (docs/rope.md)."""

    ik: float
    physics: float
    render: float


def make_task(
    start_left: np.ndarray,
    start_right: np.ndarray,
    index: int | None = None,
    obstacles: tuple[geometry.Box, ...] = geometry.OBSTACLES,
    goal: tuple[float, float, float] = geometry.GOAL,
    goal_radius: float = geometry.GOAL_RADIUS,
) -> dict[str, Any]:
    """A task as JSON-able values (``info["task"]``): the goal and one pair of gripper starts, and the
    obstacles where they are not the task's own (so the cost checks collisions against what the env built)."""
    task: dict[str, Any] = {
        "goal": [float(v) for v in goal],
        "goal_radius": float(goal_radius),
        "start_left": [float(v) for v in start_left],
        "start_right": [float(v) for v in start_right],
        "rope_length": geometry.ROPE_LENGTH,
        "index": index,
    }
    if obstacles != geometry.OBSTACLES:
        task["obstacles"] = geometry.boxes_to_json(obstacles)
    return task


def _quat_between(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    """Shortest rotation taking unit vector a onto unit vector b, as PyBullet's (x, y, z, w)."""
    c = float(np.dot(a, b))
    if c < -1.0 + 1e-9:  # opposite: any perpendicular axis
        axis = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(axis) < 1e-6:
            axis = np.cross(a, [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return (float(axis[0]), float(axis[1]), float(axis[2]), 0.0)
    v = np.cross(a, b)
    q = np.array([v[0], v[1], v[2], 1.0 + c])
    q /= np.linalg.norm(q)
    return (float(q[0]), float(q[1]), float(q[2]), float(q[3]))


def sagging_rope(p_left: np.ndarray, p_right: np.ndarray, length: float, segments: int) -> np.ndarray:
    """``segments + 1`` nodes of a parabola hanging between the grippers with arc length ``length``."""
    s = np.linspace(0.0, 1.0, 401)
    chord = p_right - p_left

    def curve(sag: float) -> np.ndarray:
        return p_left + s[:, None] * chord - (sag * 4.0 * s * (1.0 - s))[:, None] * np.array([0.0, 1.0, 0.0])

    def arc(sag: float) -> float:
        return float(np.linalg.norm(np.diff(curve(sag), axis=0), axis=1).sum())

    lo, hi = 0.0, length
    if arc(0.0) < length:
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if arc(mid) < length else (lo, mid)
    pts = curve(lo)
    cum = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    targets = np.linspace(0.0, cum[-1], segments + 1)
    return np.stack([np.interp(targets, cum, pts[:, a]) for a in range(3)], axis=1)


class RopeEnv:
    """The rope task (registered as ``rope`` and in the settings of :data:`lvspc_rope.plugin.ENVS`)."""

    def __init__(
        self,
        resolution: int = 64,
        max_steps: int = MAX_STEPS,
        taut: tuple[float, float] = geometry.TAUT_RANGE,
        obstacles: tuple[geometry.Box, ...] = geometry.OBSTACLES,
        show_arms: bool = True,
        joint_forces: tuple[float, ...] = (JOINT_FORCE,) * ARM_JOINTS,
        goal: tuple[float, float, float] = geometry.GOAL,
        goal_radius: float = geometry.GOAL_RADIUS,
    ) -> None:
        """``taut``: the starts' gripper distance as a range of fractions of the rope's length (training
        episodes and test tasks alike); ``obstacles``: the boxes to build (``geometry.obstacles(...)`` varies the
        protrusions); ``show_arms``: False hides the arms from the camera (RGB and depth), so the grippers must be read
        from the rope; ``joint_forces``: the position controllers' force limit per joint (``IIWA_TORQUE_LIMITS`` for
        the real arm's); ``goal``, ``goal_radius``: where the rope's centre must come (the gap's centre by default;
        ``geometry.DEEP_GOAL`` lies below the protrusions). The registered envs set these in
        :data:`lvspc_rope.plugin.ENVS`."""
        if not 0.0 < taut[0] <= taut[1] <= 1.0:
            raise ValueError(f"taut={taut}: it must be a range (low, high) with 0 < low <= high <= 1 (fractions of the rope's length)")
        self.taut = (float(taut[0]), float(taut[1]))
        if len(joint_forces) != ARM_JOINTS or min(joint_forces) <= 0.0:
            raise ValueError(f"joint_forces={joint_forces}: give {ARM_JOINTS} positive force limits (N·m), one per joint")
        self.joint_forces = tuple(float(f) for f in joint_forces)
        self.goal, self.goal_radius = geometry.check_goal(goal, goal_radius)
        self.obstacles = tuple(obstacles)
        self.show_arms = show_arms
        self._snag_names = frozenset(b.name for b in self.obstacles if b.snag)
        self.camera = Camera(resolution, resolution)
        self.image_spec = ImageSpec(resolution, resolution, streams=(3, 1), stream_names=("rgb", "depth"))
        self.action_low = np.full(6, -geometry.MAX_STEP)
        self.action_high = np.full(6, geometry.MAX_STEP)
        self.max_steps = max_steps
        self.field = rope_distance_field(obstacles=self.obstacles, goal=self.goal)
        self._client = pb.connect(pb.DIRECT)
        self._view = self.camera.view_matrix()
        self._proj = self.camera.projection_matrix()
        self._ws_lo = np.asarray(geometry.WORKSPACE_LOWER)
        self._ws_hi = np.asarray(geometry.WORKSPACE_UPPER)
        self._task: dict[str, Any] | None = None
        self._steps = 0
        self.timings = StepTimings(0.0, 0.0, 0.0)

    # ----------------------------------------------------------------------------------- protocol
    def test_tasks(self) -> list[dict[str, Any]]:
        return [
            make_task(left, right, i, self.obstacles, self.goal, self.goal_radius)
            for i, (left, right) in enumerate(geometry.test_starts(10, self.taut))
        ]

    def reset(
        self, *, seed: int | None = None, options: Mapping[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        task = (options or {}).get("task")
        if task is None:
            left, right = geometry.start_distribution(np.random.default_rng(seed), self.taut)
            task = make_task(left, right, obstacles=self.obstacles, goal=self.goal, goal_radius=self.goal_radius)
        elif geometry.task_obstacles(task) != self.obstacles:
            raise ValueError(
                "the task's obstacles are not the ones this env built: make the task with make_task(..., "
                "obstacles=env.obstacles), or build RopeEnv(obstacles=...) with the task's"
            )
        elif (
            tuple(float(v) for v in task.get("goal", geometry.GOAL)) != self.goal
            or float(task.get("goal_radius", geometry.GOAL_RADIUS)) != self.goal_radius
        ):
            raise ValueError(
                f"the task's goal {task.get('goal')} (radius {task.get('goal_radius')}) is not this env's {self.goal} "
                f"(radius {self.goal_radius}): make the task with make_task(..., goal=env.goal, goal_radius=env.goal_radius)"
            )
        self._task = {  # JSON-able: arrays become lists of floats, the obstacles a list of box dicts
            k: ([float(x) for x in v] if isinstance(v, (list, tuple, np.ndarray)) else v)
            for k, v in task.items()
            if k != "obstacles"
        }
        if self.obstacles != geometry.OBSTACLES:
            self._task["obstacles"] = geometry.boxes_to_json(self.obstacles)
        self._build(np.asarray(task["start_left"], dtype=np.float64), np.asarray(task["start_right"], dtype=np.float64))
        self._steps = 0
        contacts = self._contacts()
        return self._render(), self._info(contacts)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if self._task is None:
            raise RuntimeError("call reset() before step()")

        a = np.clip(np.asarray(action, dtype=np.float64).reshape(6), self.action_low, self.action_high)
        self._targets = self._limit_targets(self._targets[0] + a[:3], self._targets[1] + a[3:])
        t0 = time.perf_counter()
        for arm, target in zip(self._arms, self._targets):
            self._command_arm(arm, target)
        t1 = time.perf_counter()
        contacts: set[tuple[int, str]] = set()
        for _ in range(SUBSTEPS):
            pb.stepSimulation(physicsClientId=self._client)
            contacts |= self._contacts()
        t2 = time.perf_counter()
        obs = self._render()
        t3 = time.perf_counter()
        self.timings = StepTimings(ik=t1 - t0, physics=t2 - t1, render=t3 - t2)
        self._steps += 1
        info = self._info(contacts)
        terminated = bool(info["goal_reached"])
        truncated = self._steps >= self.max_steps and not terminated
        return obs, -float(info["env_cost"]), terminated, truncated, info

    def close(self) -> None:
        if self._client is not None and pb.isConnected(self._client):
            pb.disconnect(self._client)
        self._client = None

    def __del__(self) -> None:  # PyBullet clients are process-wide resources
        try:
            self.close()
        except Exception:
            pass

    # ----------------------------------------------------------------------------------- state
    def gripper_positions(self) -> np.ndarray:
        """[p_L, p_R] ``[6]``: where the arms hold the rope (world frame)."""
        out = []
        for arm in self._arms:
            pos, orn = pb.getLinkState(arm, EE_LINK, computeForwardKinematics=True, physicsClientId=self._client)[4:6]
            rot = np.asarray(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)
            out.append(np.asarray(pos) + rot[:, 2] * TOOL_OFFSET)
        return np.concatenate(out)

    def rope_nodes(self) -> np.ndarray:
        """``[segments + 1, 3]``: the rope's ends and the joints between its capsules."""
        half = 0.5 * self._segment_length
        starts, ends = [], []
        for body in self._rope:
            pos, orn = pb.getBasePositionAndOrientation(body, physicsClientId=self._client)
            axis = np.asarray(pb.getMatrixFromQuaternion(orn)).reshape(3, 3)[:, 2]
            starts.append(np.asarray(pos) - half * axis)
            ends.append(np.asarray(pos) + half * axis)
        starts, ends = np.asarray(starts), np.asarray(ends)
        joints = 0.5 * (ends[:-1] + starts[1:])
        return np.concatenate([starts[:1], joints, ends[-1:]], axis=0)

    def rope_centre(self) -> np.ndarray:
        nodes = self.rope_nodes()
        return nodes[len(nodes) // 2]

    # ----------------------------------------------------------------------------------- internals
    def _limit_targets(self, left: np.ndarray, right: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Keep gripper targets in the workspace and no further apart than the rope allows."""
        left = np.clip(left, self._ws_lo, self._ws_hi)
        right = np.clip(right, self._ws_lo, self._ws_hi)
        d = right - left
        dist = float(np.linalg.norm(d))
        if dist > geometry.MAX_GRIPPER_DISTANCE:
            mid = 0.5 * (left + right)
            d *= geometry.MAX_GRIPPER_DISTANCE / dist
            left, right = mid - 0.5 * d, mid + 0.5 * d
        return left, right

    def _flange_target(self, gripper: np.ndarray) -> np.ndarray:
        return gripper + np.array([0.0, TOOL_OFFSET, 0.0])  # the flange points down: it is above the gripper

    def _ik(self, arm: int, gripper: np.ndarray) -> list[float]:
        return list(
            pb.calculateInverseKinematics(
                arm,
                EE_LINK,
                self._flange_target(gripper).tolist(),
                EE_DOWN,
                lowerLimits=self._lower,
                upperLimits=self._upper,
                jointRanges=self._ranges,
                restPoses=list(REST_POSE),
                maxNumIterations=50,
                residualThreshold=1e-5,
                physicsClientId=self._client,
            )
        )

    def _command_arm(self, arm: int, gripper: np.ndarray) -> None:
        q = self._ik(arm, gripper)
        pb.setJointMotorControlArray(
            arm,
            list(range(ARM_JOINTS)),
            pb.POSITION_CONTROL,
            targetPositions=q,
            positionGains=[POSITION_GAIN] * ARM_JOINTS,
            forces=list(self.joint_forces),
            physicsClientId=self._client,
        )

    def _box(self, box: geometry.Box, colour: tuple[float, float, float, float]) -> int:
        c = self._client
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=box.half_extents, physicsClientId=c)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=box.half_extents, rgbaColor=colour, physicsClientId=c)
        body = pb.createMultiBody(0.0, col, vis, basePosition=box.centre, physicsClientId=c)
        pb.changeDynamics(body, -1, lateralFriction=1.0 if box.snag else 0.6, physicsClientId=c)
        return body

    def _build(self, start_left: np.ndarray, start_right: np.ndarray) -> None:
        c = self._client
        pb.resetSimulation(physicsClientId=c)
        pb.setGravity(0.0, -9.81, 0.0, physicsClientId=c)
        pb.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / PHYSICS_HZ, numSolverIterations=SOLVER_ITERATIONS, physicsClientId=c
        )
        pb.setAdditionalSearchPath(pybullet_data.getDataPath(), physicsClientId=c)
        self._box(geometry.TABLE, TABLE_COLOUR)
        self._obstacles = {self._box(b, OBSTACLE_COLOUR): b for b in self.obstacles}

        self._arms = []
        for base, yaw in zip(ARM_BASES, (0.0, math.pi)):
            # yaw about the URDF's own z (the world's y) so each arm's x axis points at the gap
            orn = pb.multiplyTransforms([0, 0, 0], _Z_TO_Y, [0, 0, 0], pb.getQuaternionFromEuler([0, 0, yaw]))[1]
            arm = pb.loadURDF(ARM_URDF, base, orn, useFixedBase=True, physicsClientId=c)
            if not self.show_arms:  # alpha 0: the TinyRenderer draws neither colour nor depth for them
                for link in range(-1, ARM_JOINTS):
                    pb.changeVisualShape(arm, link, rgbaColor=[1.0, 1.0, 1.0, 0.0], physicsClientId=c)
            self._arms.append(arm)
        info = [pb.getJointInfo(self._arms[0], j, physicsClientId=c) for j in range(ARM_JOINTS)]
        self._lower = [float(i[8]) for i in info]
        self._upper = [float(i[9]) for i in info]
        self._ranges = [u - lo for u, lo in zip(self._upper, self._lower)]

        self._targets = self._limit_targets(start_left, start_right)
        for arm, target in zip(self._arms, self._targets):
            for j, q in enumerate(REST_POSE):
                pb.resetJointState(arm, j, q, physicsClientId=c)
            for _ in range(30):  # iterate IK from the rest pose until the gripper is at its start
                for j, q in enumerate(self._ik(arm, target)):
                    pb.resetJointState(arm, j, q, physicsClientId=c)
            self._command_arm(arm, target)
        grippers = self.gripper_positions()
        self._build_rope(grippers[:3], grippers[3:])
        for _ in range(SETTLE_SUBSTEPS):
            pb.stepSimulation(physicsClientId=c)

    def _build_rope(self, p_left: np.ndarray, p_right: np.ndarray) -> None:
        c = self._client
        n = geometry.ROPE_SEGMENTS
        nodes = sagging_rope(p_left, p_right, geometry.ROPE_LENGTH, n)
        self._segment_length = geometry.ROPE_LENGTH / n
        half = 0.5 * self._segment_length
        col = pb.createCollisionShape(
            pb.GEOM_CAPSULE, radius=geometry.ROPE_RADIUS, height=self._segment_length, physicsClientId=c
        )
        vis = pb.createVisualShape(
            pb.GEOM_CAPSULE, radius=geometry.ROPE_RADIUS, length=self._segment_length, rgbaColor=ROPE_COLOUR,
            physicsClientId=c,
        )
        self._rope = []
        for i in range(n):
            direction = nodes[i + 1] - nodes[i]
            direction /= np.linalg.norm(direction)
            orn = _quat_between(np.array([0.0, 0.0, 1.0]), direction)
            centre = nodes[i] + half * direction
            body = pb.createMultiBody(ROPE_MASS, col, vis, basePosition=centre.tolist(), baseOrientation=orn, physicsClientId=c)
            pb.changeDynamics(
                body, -1, lateralFriction=0.6, linearDamping=0.2, angularDamping=0.2, physicsClientId=c
            )
            self._rope.append(body)
        for i in range(n - 1):
            a, b = self._rope[i], self._rope[i + 1]
            pb.setCollisionFilterPair(a, b, -1, -1, 0, physicsClientId=c)
            pb.createConstraint(
                a, -1, b, -1, pb.JOINT_POINT2POINT, [0, 0, 0], [0, 0, half], [0, 0, -half], physicsClientId=c
            )
        ends = ((self._rope[0], [0.0, 0.0, -half]), (self._rope[-1], [0.0, 0.0, half]))
        for arm, (body, pivot) in zip(self._arms, ends):
            # constraint frames are relative to the link's centre of mass, not its URDF frame
            com = pb.getDynamicsInfo(arm, EE_LINK, physicsClientId=c)[3]
            tool = [-com[0], -com[1], TOOL_OFFSET - com[2]]
            for link in range(ARM_JOINTS):
                for seg in (self._rope[:2] if body == self._rope[0] else self._rope[-2:]):
                    pb.setCollisionFilterPair(arm, seg, link, -1, 0, physicsClientId=c)
            pb.createConstraint(
                arm, EE_LINK, body, -1, pb.JOINT_POINT2POINT, [0, 0, 0], tool, pivot, physicsClientId=c
            )
        self._rope_index = {body: i for i, body in enumerate(self._rope)}

    def _contacts(self) -> set[tuple[int, str]]:
        """(rope segment, obstacle name) pairs touching now."""
        found: set[tuple[int, str]] = set()
        for body, box in self._obstacles.items():
            for point in pb.getContactPoints(bodyA=body, physicsClientId=self._client):
                seg = self._rope_index.get(point[2])
                if seg is not None:
                    found.add((seg, box.name))
        return found

    def _render(self) -> np.ndarray:
        cam = self.camera
        _, _, rgba, depth, _ = pb.getCameraImage(
            cam.width,
            cam.height,
            self._view,
            self._proj,
            renderer=pb.ER_TINY_RENDERER,
            flags=pb.ER_NO_SEGMENTATION_MASK,
            shadow=0,
            lightDirection=[0.3, 1.0, 0.5],
            physicsClientId=self._client,
        )
        rgb = np.asarray(rgba, dtype=np.uint8).reshape(cam.height, cam.width, 4)[..., :3]
        d = cam.normalised_depth(cam.linear_depth(np.asarray(depth, dtype=np.float64).reshape(cam.height, cam.width)))
        out = np.empty((4, cam.height, cam.width), dtype=np.float32)
        out[:3] = rgb.transpose(2, 0, 1) / np.float32(255.0)
        out[3] = d
        return out

    def _info(self, contacts: set[tuple[int, str]]) -> dict[str, Any]:
        nodes = self.rope_nodes()
        centre = nodes[len(nodes) // 2]
        grippers = self.gripper_positions()
        reached = bool(np.linalg.norm(centre - np.asarray(self.goal)) <= self.goal_radius)
        snags = sorted([seg, name] for seg, name in contacts if name in self._snag_names)
        events = {"goal_reached": reached, "snagged": bool(snags), "obstacle_contact": bool(contacts)}
        return {
            "goal_reached": reached,
            "failed": False,
            "failure_reason": None,
            "events": events,
            "true_state": np.concatenate([grippers, nodes.reshape(-1)]),
            "env_cost": float(self.field(centre)),
            "task": dict(self._task or {}),
            "rope_centre": centre,
            "gripper_positions": grippers,
            "gripper_targets": np.concatenate(self._targets),  # where the arms were told to hold the rope
            "contacts": len(contacts),
            "snag_contacts": snags,
        }
