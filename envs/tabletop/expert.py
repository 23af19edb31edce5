"""The scripted demonstrator of the tabletop suite: pick a cup with a side grasp, then pour from it.

Pick: from the neutral ready pose, swing to a pre-grasp pose behind the cup (tool horizontal,
pointing from the arm's base at the cup, fingers closing across it), approach, close, lift.
Pour: carry the cup over the bowl, then turn the wrist about the tool axis while keeping the cup's
mouth above the bowl's centre - part of the way for "a little", all the way for "everything" -
hold, and turn back. Each demonstration varies its speed, the path's via point, the grasp
height and a small lateral grasp offset, as a person's would.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import mujoco
import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from ..common.world import GRIPPER_CLOSED, GRIPPER_OPEN, TABLE_TOP, TOOL_DOWN, DualArmWorld
from .objects import APPROACH, CUP_HEIGHT, ObjectKind
from .world import TabletopWorld

GRASP_HEIGHT = 0.065  # tool centre above the table when grasping (the cup is 0.10 m tall)
LIFT = 0.15
POUR_CLEARANCE = 0.11  # cup mouth above the bowl's rim while upright over it
# a container taller than the cup holds its mouth higher, by twice the extra height: a 12 cm glass
# whose mouth was 2 cm higher still caught the bowl's rim with its lower edge as it turned
TALLER_CLEARANCE = 2.0
# the balls leave the turning cup's lip sideways: on 12 tuning scenes they crossed the rim 2.9 cm
# (sd 1.2) across the approach from the mouth, so the mouth aims that far the other way
BALL_DRIFT = 0.029
TILT_DEG = {"little": 92.0, "everything": 170.0}  # wrist rotation (deg), chosen on tuning scenes
CLOSE_STEPS, HOLD_STEPS = 12, 15
# "a little" that delivered nothing at its tilt (4 of 39 such pours on the tuning scenes) turns on
# slowly, watching the balls as a person would, until the first one leaves, then turns back
LITTLE_MAX_DEG, LITTLE_STEP_DEG = 130.0, 1.0
# Tried for "a little" and dropped: holding the tilt 40 steps (8 tuning scenes looked better; on 20
# untuned scenes it delivered 0.72 of the balls, the right amount in 3 of 12 pours, against 32 of
# 39 with 15 steps on the 73 scenes of a collection), and stopping the turn once a ball had left
# (0.85-0.94 delivered: once balls roll at that angle they all go).


@dataclass
class Style:
    speed: float  # scales every segment's duration (1 = nominal)
    via: float  # lateral offset of the pre-grasp (m): the approach path bends
    grasp_dz: float  # grasp height offset (m)
    grasp_dy: float  # grasp offset across the approach (m)

    @classmethod
    def nominal(cls) -> Style:
        return cls(speed=1.0, via=0.0, grasp_dz=0.0, grasp_dy=0.0)

    @classmethod
    def sample(cls, rng: np.random.Generator) -> Style:
        return cls(
            speed=float(rng.uniform(0.8, 1.25)),
            via=float(rng.uniform(-0.04, 0.04)),
            grasp_dz=float(rng.uniform(-0.008, 0.008)),
            grasp_dy=float(rng.uniform(-0.003, 0.003)),
        )


def side_grasp_frame(direction_xy: np.ndarray) -> np.ndarray:
    """Tool frame pointing horizontally along `direction_xy`; fingers close across it, horizontally."""
    z = np.array([*direction_xy, 0.0]) / np.linalg.norm(direction_xy)
    x = np.array([-z[1], z[0], 0.0])
    return np.column_stack([x, np.cross(z, x), z])


class TabletopExpert:
    """Joint targets for the acting arm, one control step at a time (`pick`, then `pour`)."""

    def __init__(self, world: TabletopWorld, rng: np.random.Generator | None, arm: str | None = None) -> None:
        """`world` may be anything with the world's planning interface (the oracle passes what it
        observed); without `rng` the motions have the nominal style. `arm`: the world's acting one
        unless named (the describe suite's experts move both)."""
        self.world = world
        self.arm = arm or world.acting
        self.ik = world.ik[self.arm]
        self.style = Style.sample(rng) if rng is not None else Style.nominal()
        self.joints = world.arm_joints(self.arm)
        self.base_xy = world.base_xy(self.arm)

    # --- motion primitives ------------------------------------------------------------------
    def move(self, pos: np.ndarray, mat: np.ndarray, seconds: float, grip: float) -> Iterator[tuple]:
        """Smooth (cosine-profiled) straight-line motion with slerped orientation to a tool pose."""
        p0, m0 = self.ik.site_pose(self.joints)
        turn = Slerp([0, 1], Rotation.from_matrix([m0, mat]))
        steps = max(2, int(round(seconds * self.style.speed * 20)))
        for i in range(1, steps + 1):
            s = 0.5 - 0.5 * np.cos(np.pi * i / steps)
            self.joints = self.ik.solve(self.joints, p0 + (pos - p0) * s, turn(s).as_matrix(), iterations=5)
            yield self.joints.copy(), grip

    def move_joints(self, target: np.ndarray, seconds: float, grip: float) -> Iterator[tuple]:
        """Smooth (cosine-profiled) motion in joint space, for approaches where the Cartesian path
        does not matter but the arm's configuration at the end does."""
        start = self.joints.copy()
        steps = max(2, int(round(seconds * self.style.speed * 20)))
        for i in range(1, steps + 1):
            s = 0.5 - 0.5 * np.cos(np.pi * i / steps)
            self.joints = start + (target - start) * s
            yield self.joints.copy(), grip

    def hold(self, steps: int, grip: float) -> Iterator[tuple]:
        for _ in range(steps):
            yield self.joints.copy(), grip

    # --- the two sub-tasks ------------------------------------------------------------------
    def pick(self, cup: ObjectKind) -> Iterator[tuple]:
        cup_xy = self.world.object_position(cup.name)[:2]
        direction = (cup_xy - self.base_xy) / np.linalg.norm(cup_xy - self.base_xy)
        across = np.array([-direction[1], direction[0]])
        frame = side_grasp_frame(direction)
        grasp = np.array(
            [*(cup_xy + self.style.grasp_dy * across), TABLE_TOP[2] + GRASP_HEIGHT + self.style.grasp_dz]
        )
        pre = grasp - APPROACH * np.array([*direction, 0.0]) + np.array([*(self.style.via * across), 0.03])
        yield from self.move(pre, frame, 1.8, GRIPPER_OPEN)
        yield from self.move(grasp, frame, 1.0, GRIPPER_OPEN)
        yield from self.hold(CLOSE_STEPS, GRIPPER_CLOSED)
        yield from self.move(grasp + np.array([0, 0, LIFT]), frame, 1.0, GRIPPER_CLOSED)

    def _tilt_until_a_ball_leaves(self, cup: ObjectKind, tilt: float, tool_for) -> Iterator[tuple]:
        while self.world.balls_left(cup.name) == 0 and tilt < LITTLE_MAX_DEG:
            tilt += LITTLE_STEP_DEG
            self.joints = self.ik.solve(self.joints, *tool_for(tilt, 0.03), iterations=5)
            yield self.joints.copy(), GRIPPER_CLOSED

    def pour(
        self, cup: ObjectKind, bowl: ObjectKind, amount: str, turn_deg: float | None = None
    ) -> Iterator[tuple]:
        """Carry the cup over the bowl, turn, hold, turn back. `turn_deg` fixes the wrist's turn and
        stops the watching (a probe of how much a turn delivers); by default the amount's turn, and
        for "a little" on until a ball has left."""
        tool_pos, tool_mat = self.world.tcp_pose(self.arm)
        cup_pos, cup_mat = self.world.object_pose(cup.name)
        mouth_in_tool = tool_mat.T @ (cup_pos + cup_mat @ np.array([0, 0, cup.height / 2]) - tool_pos)
        bowl_xy = self.world.object_position(bowl.name)[:2]
        direction = (bowl_xy - self.base_xy) / np.linalg.norm(bowl_xy - self.base_xy)
        frame = side_grasp_frame(direction)
        across = frame[:2, 0]  # the tool's x axis: horizontal, across the approach
        clearance = POUR_CLEARANCE + TALLER_CLEARANCE * max(0.0, cup.height - CUP_HEIGHT)
        mouth = np.array([*(bowl_xy + BALL_DRIFT * across), TABLE_TOP[2] + bowl.height + clearance])

        def tool_for(tilt_deg: float, lower: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
            mat = frame @ Rotation.from_rotvec([0, 0, np.radians(tilt_deg)]).as_matrix()
            return mouth - np.array([0, 0, lower]) - mat @ mouth_in_tool, mat

        yield from self.move(*tool_for(0.0), 1.8, GRIPPER_CLOSED)
        tilt = TILT_DEG[amount] if turn_deg is None else turn_deg
        steps = max(2, int(round(1.4 * self.style.speed * 20)))
        for i in range(1, steps + 1):  # turn about the mouth, lowering it a little toward the bowl
            s = 0.5 - 0.5 * np.cos(np.pi * i / steps)
            self.joints = self.ik.solve(self.joints, *tool_for(tilt * s, 0.03 * s), iterations=5)
            yield self.joints.copy(), GRIPPER_CLOSED
        yield from self.hold(HOLD_STEPS, GRIPPER_CLOSED)
        if amount == "little" and turn_deg is None:
            yield from self._tilt_until_a_ball_leaves(cup, tilt, tool_for)
        yield from self.move(*tool_for(0.0), 1.0, GRIPPER_CLOSED)
        yield from self.hold(5, GRIPPER_CLOSED)


READY_REACH, READY_HEIGHT = 0.5, 0.2  # the neutral start: in front of the base, above the table
_READY_CACHE: dict[tuple[str, float, float, bool], np.ndarray] = {}


def ready_joints(
    world: DualArmWorld,
    arm: str,
    reach: float = READY_REACH,
    height: float = READY_HEIGHT,
    down: bool = False,
) -> np.ndarray:
    """`arm`'s neutral start pose (tool horizontal, pointing at the table centre, or pointing `down`;
    `reach` from the base and `height` above the table), solved once."""
    key = (arm, reach, height, down)
    if key not in _READY_CACHE:
        base = world.base_xy(arm)
        direction = -base / np.linalg.norm(base)
        pos = np.array([*(base + reach * direction), TABLE_TOP[2] + height])
        frame = TOOL_DOWN[arm] if down else side_grasp_frame(direction)
        q = world.ik[arm].solve_global(pos, frame, raised_elbow(world, arm))
        if q is None:
            raise RuntimeError(f"no IK solution for the {arm} arm's ready pose")
        _READY_CACHE[key] = q
    return _READY_CACHE[key].copy()


def raised_elbow(world: DualArmWorld, arm: str):
    """An IK preference for the elbow-up branch: the forearm's and wrist's height, negated, so
    that the arm reaches over the table rather than through it."""
    ik = world.ik[arm]
    prefix = world.arm[arm].robot_model.naming_prefix
    bodies = [
        mujoco.mj_name2id(world.mj_model, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}{n}")
        for n in ("forearm_link", "wrist_1_link")
    ]
    return lambda q: -sum(ik.body_height(q, b) for b in bodies)
