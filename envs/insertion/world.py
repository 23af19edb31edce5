"""The dual-UR5e world with the bracket and pegs: start pose, predefined grasp and lift, success.

Both arms relay one command: the pose of the bracket (`BracketRelay`); each arm's tool target is
that pose composed with its fixed grasp, solved to joint targets by IK every control step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..common.ik import rotation_error
from ..common.world import (
    ARMS,
    GRIPPER_CLOSED,
    GRIPPER_OPEN,
    TABLE_TOP,
    TOOL_DOWN,
    DualArmWorld,
    joint_controller_config,
)
from .scene import (
    BRACKET_MASS,
    GRASP,
    GROMMETS,
    HOLE_HALF_WIDTH,
    PLATE_THICKNESS,
    START_CENTRE,
    make_bracket,
    make_pegs,
    peg_positions,
)
from .suite import JOINT_KP

VARIATION = 0.03  # start pose varied uniformly within +-3 cm in x and y
SEATED_HEIGHT = TABLE_TOP[2] + PLATE_THICKNESS / 2  # bracket centre resting on the table
SEATED_TOLERANCE = 0.006  # "down on the pegs": centre at most this far above the resting height
RELEASED_OPENING = 0.04  # metres between the finger pads: the gripper has let go
GRASP_STEPS, SETTLE_STEPS = 12, 10  # control steps of the predefined grasp


def pose_matrix(pos: np.ndarray, mat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    return np.asarray(pos, dtype=np.float64).copy(), np.asarray(mat, dtype=np.float64).copy()


def body_velocity(model: mujoco.MjModel, data: mujoco.MjData, body_id: int) -> tuple[np.ndarray, np.ndarray]:
    """(linear, angular) velocity of a body in the world frame."""
    velocity = np.empty(6)  # [angular, linear]
    mujoco.mj_objectVelocity(model, data, mujoco.mjtObj.mjOBJ_BODY, body_id, velocity, 0)
    return velocity[3:], velocity[:3]


def spring_wrench(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    body_id: int,
    pos: np.ndarray,
    mat: np.ndarray,
    stiffness: float,
    damping: float,
    reach: float = 0.02,
    moving: np.ndarray | None = None,
) -> np.ndarray:
    """The wrench (force, torque; world frame) of a spring-damper pulling a body toward the pose
    (pos, mat), whose anchor moves at `moving` m/s (still when None).

    The rotational gains are the linear ones times `reach` squared, as for a hand holding the body
    over a patch of that size; stiffer rotation would be unstable on the bracket's small inertia.
    """
    linear, angular = body_velocity(model, data, body_id)
    anchor_velocity = np.zeros(3) if moving is None else moving
    force = stiffness * (pos - data.xpos[body_id]) + damping * (anchor_velocity - linear)
    rotation = rotation_error(mat, data.xmat[body_id].reshape(3, 3))
    torque = reach**2 * (stiffness * rotation - damping * angular)
    return np.concatenate([force, torque])


def spring(
    body_id: int,
    pos: np.ndarray,
    mat: np.ndarray,
    stiffness: float,
    damping: float,
    weight: float = 0.0,
    reach: float = 0.02,
):
    """A `spring_wrench` toward a fixed pose (a hand or a clamp), plus support of `weight` kg."""
    pos, mat = np.array(pos), np.array(mat)

    def wrench(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        result = spring_wrench(model, data, body_id, pos, mat, stiffness, damping, reach)
        result[2] += weight * 9.81
        return result

    return wrench


class InsertionWorld(DualArmWorld):
    """Scene, reset (start pose, grasp, lift, F/T zeroing) and success of the insertion task."""

    def __init__(self, variation: bool = False, joint_kp: float = JOINT_KP, **world_options) -> None:
        self.variation = variation
        world_options.setdefault("controller_config", joint_controller_config(joint_kp))  # benches pass OSC
        super().__init__(**world_options)

    def _scene_objects(self) -> list:
        self.bracket = make_bracket()
        self.pegs = make_pegs()
        return [self.bracket, self.pegs]

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.mj_model
        self.bracket_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.bracket.root_body)
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, self.bracket.joints[0])
        self.bracket_qpos = m.jnt_qposadr[joint]
        self.bracket_qvel = m.jnt_dofadr[joint]
        self.pegs_xyz = peg_positions()

    # --- state -----------------------------------------------------------------------------
    def bracket_pose(self) -> tuple[np.ndarray, np.ndarray]:
        d = self.mj_data
        return pose_matrix(d.xpos[self.bracket_body], d.xmat[self.bracket_body].reshape(3, 3))

    def bracket_velocity(self) -> np.ndarray:
        """Linear velocity of the bracket (m/s, world frame)."""
        return body_velocity(self.mj_model, self.mj_data, self.bracket_body)[0]

    def bracket_state(self) -> np.ndarray:
        """Position and quaternion (wxyz) of the bracket: observation.environment_state."""
        d = self.mj_data
        return np.concatenate([d.xpos[self.bracket_body], d.xquat[self.bracket_body]])

    def hole_offsets(self) -> np.ndarray:
        """Each peg's xy offset from its grommet's centre, in the bracket frame (metres)."""
        pos, mat = self.bracket_pose()
        local = (self.pegs_xyz - pos) @ mat
        return local[:, :2] - GROMMETS

    def seated(self) -> bool:
        pos, _ = self.bracket_pose()
        inside = np.all(np.abs(self.hole_offsets()) < HOLE_HALF_WIDTH, axis=1)
        return bool(pos[2] < SEATED_HEIGHT + SEATED_TOLERANCE and inside.all())

    def released(self) -> bool:
        return all(self.gripper_opening(a) > RELEASED_OPENING for a in ARMS)

    def success(self) -> bool:
        """All four grommets down on their pegs and both grippers open."""
        return self.seated() and self.released()

    # --- reset: start pose, predefined grasp and lift ---------------------------------------
    def start_pose(self, rng: np.random.Generator) -> np.ndarray:
        centre = START_CENTRE + np.array([0.0, 0.0, TABLE_TOP[2]])
        if self.variation:
            centre[:2] += rng.uniform(-VARIATION, VARIATION, size=2)
        return centre

    def tool_targets(self, pos: np.ndarray, mat: np.ndarray) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Where each gripper's tool point must be for the bracket to be at (pos, mat)."""
        return {a: (pos + mat @ p, mat @ r) for a, (p, r) in self.grasp.items()}

    def held_poses(self) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each tool's pose in the bracket frame now."""
        pos, mat = self.bracket_pose()
        poses = {}
        for a in ARMS:
            tool_pos, tool_mat = self.tcp_pose(a)
            poses[a] = (mat.T @ (tool_pos - pos), mat.T @ tool_mat)
        return poses

    def measure_grasp(self) -> None:
        """Each tool's pose in the bracket frame as the fingers actually hold it."""
        self.grasp = self.held_poses()

    def _place_objects(self, rng: np.random.Generator) -> None:
        d = self.mj_data
        pos, mat = self.start_pose(rng), np.eye(3)
        d.qpos[self.bracket_qpos : self.bracket_qpos + 3] = pos
        d.qpos[self.bracket_qpos + 3 : self.bracket_qpos + 7] = (1, 0, 0, 0)
        d.qvel[self.bracket_qvel : self.bracket_qvel + 6] = 0
        self.grasp = {a: (GRASP[a], TOOL_DOWN[a]) for a in ARMS}  # the planned grasp
        targets = self.tool_targets(pos, mat)
        joints = []
        for a in ARMS:
            q = self.ik[a].solve(self.arm[a].init_qpos, *targets[a], iterations=200, tolerance=1e-7)
            self.set_arm_joints(a, q)
            joints.append(q)
            self.arm[a].gripper["right"].current_action = np.full(1, GRIPPER_OPEN)
        joints = np.concatenate(joints)
        # a fixture holds the bracket while the fingers close, then lets go: the arms carry it
        self.push(
            "fixture", self.bracket_body, spring(self.bracket_body, pos, mat, 3000.0, 60.0, BRACKET_MASS)
        )
        for _ in range(GRASP_STEPS):
            self.act(joints, np.full(2, GRIPPER_CLOSED))
        self.push("fixture", self.bracket_body, None)
        for _ in range(SETTLE_STEPS):
            self.act(joints, np.full(2, GRIPPER_CLOSED))
        self.zero_wrench()
        self.measure_grasp()
        self.start_joints = joints


class BracketRelay:
    """Turns a commanded bracket pose into both arms' joint targets (IK warm-started each step)."""

    def __init__(self, world: InsertionWorld) -> None:
        self.world = world
        self.joints = world.start_joints.copy()
        self.pos, self.mat = world.bracket_pose()

    def command(self, pos: np.ndarray, mat: np.ndarray) -> np.ndarray:
        self.pos, self.mat = np.asarray(pos, dtype=np.float64), np.asarray(mat, dtype=np.float64)
        targets = self.world.tool_targets(self.pos, self.mat)
        parts = []
        for i, a in enumerate(ARMS):
            parts.append(self.world.ik[a].solve(self.joints[6 * i : 6 * i + 6], *targets[a]))
        self.joints = np.concatenate(parts)
        return self.joints
