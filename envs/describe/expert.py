"""The describe suite's scripted demonstrators: both arms, one control step at a time.

Each arm moves with the tabletop expert's motion primitives (cosine-profiled Cartesian moves through
the arm's IK, with a person's variation in speed and grasp); while one arm moves, the other holds
where it is. So far the twist: one arm holds the jar with a side grasp, the other grasps the lid
from above and unscrews it, then lifts it off.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
from scipy.spatial.transform import Rotation

from ..common.features import ARMS
from ..common.world import GRIPPER_CLOSED, GRIPPER_OPEN, TABLE_TOP, TOOL_DOWN
from ..tabletop.expert import CLOSE_STEPS, TabletopExpert, side_grasp_frame
from ..tabletop.objects import APPROACH
from .models import JAR_LID, SAUCEPAN_LID, THREAD_LENGTH, THREAD_PITCH
from .objects import SHAPES
from .world import DescribeWorld

WRIST_LIMIT = 2 * np.pi  # the UR5e's wrist 3 turns +-360 degrees
TWIST_TURNS = 1.25  # the thread frees the lid after one turn; a person turns on a little
TWIST_SECONDS = 3.0
LID_LIFT = 0.12
LID_GRIP_DEPTH = 0.012  # tool centre below the lid's top: the pads close on its rim
KNOB_GRIP_DEPTH = 0.012  # tool centre below the saucepan lid's knob top
TOP_GRIP_DEPTH = 0.025  # tool centre below a held object's top in a grasp from above
PICK_LIFT = 0.15
LID_SET_DOWN = 0.2  # m from the pan's centre towards the arm: where the saucepan's lid goes down


class DescribeExpert:
    """Joint targets for both arms: (12 arm joints, 2 gripper commands) per control step."""

    def __init__(self, world: DescribeWorld, rng: np.random.Generator | None) -> None:
        self.world = world
        self.arms = {arm: TabletopExpert(world, rng, arm=arm) for arm in ARMS}
        self.grips = dict.fromkeys(ARMS, GRIPPER_OPEN)

    def _steps(self, arm: str, motion: Iterator[tuple]) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` follows `motion`; the other holds its joints and its grip."""
        for _, grip in motion:
            self.grips[arm] = grip
            yield (
                np.concatenate([self.arms[a].joints for a in ARMS]),
                np.array([self.grips[a] for a in ARMS]),
            )

    def _side_grasp(self, arm: str, kind: str, height: float) -> Iterator[tuple]:
        """Approach `kind` horizontally from `arm`'s base and close on it at `height` above the table."""
        expert = self.arms[arm]
        xy = self.world.object_position(kind)[:2]
        direction = (xy - expert.base_xy) / np.linalg.norm(xy - expert.base_xy)
        frame = side_grasp_frame(direction)
        grasp = np.array([*xy, TABLE_TOP[2] + height])
        pre = grasp - APPROACH * np.array([*direction, 0.0]) + np.array([0.0, 0.0, 0.03])
        yield from expert.move(pre, frame, 1.8, GRIPPER_OPEN)
        yield from expert.move(grasp, frame, 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)

    def twist(self, holder: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`holder` holds the jar; the other arm unscrews its lid and lifts it off."""
        twister = next(a for a in ARMS if a != holder)
        yield from self._steps(holder, self._side_grasp(holder, "jar", 0.5 * SHAPES["jar"].height))
        yield from self._steps(twister, self._unscrew(twister))

    def pick(self, arm: str, kind: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` grasps `kind` from above, fingers across its narrow side, and lifts it."""
        yield from self._steps(arm, self._pick(arm, kind))

    def _pick(self, arm: str, kind: str) -> Iterator[tuple]:
        expert = self.arms[arm]
        pos, mat = self.world.object_pose(kind)
        top = pos[2] + SHAPES[kind].height / 2
        grasp = np.array([pos[0], pos[1], top - TOP_GRIP_DEPTH + expert.style.grasp_dz])
        # the fingers close along the tool's x: across a box's narrow side (its local y)
        yaw = np.arctan2(mat[1, 0], mat[0, 0]) + np.pi / 2 if kind == "box" else 0.0
        frame = _yawed(arm, _nearest_turn(yaw))
        yield from expert.move(grasp + [0.0, 0.0, 0.1], frame, 1.8, GRIPPER_OPEN)
        yield from expert.move(grasp, frame, 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)
        yield from expert.move(grasp + [0.0, 0.0, PICK_LIFT], frame, 1.2, GRIPPER_CLOSED)

    def open(self, arm: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` lifts the saucepan's lid off by its knob and puts it down beside the pan, on its
        own side of the table."""
        yield from self._steps(arm, self._lift_lid_off(arm))

    def _lift_lid_off(self, arm: str) -> Iterator[tuple]:
        expert = self.arms[arm]
        knob = self.world.object_position("saucepan_lid")[:2]
        lid_top = self.world.object_position("saucepan_lid")[2] + SAUCEPAN_LID["thickness"] / 2
        grasp = np.array([*knob, lid_top + SAUCEPAN_LID["knob_height"] - KNOB_GRIP_DEPTH])
        down = _yawed(arm, 0.0)
        yield from expert.move(grasp + [0.0, 0.0, 0.1], down, 1.8, GRIPPER_OPEN)
        yield from expert.move(grasp, down, 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)
        yield from expert.move(grasp + [0.0, 0.0, LID_LIFT], down, 1.2, GRIPPER_CLOSED)
        towards = (expert.base_xy - knob) / np.linalg.norm(expert.base_xy - knob)
        beside = np.array([*(knob + LID_SET_DOWN * towards), grasp[2] + LID_LIFT])
        yield from expert.move(beside, down, 1.5, GRIPPER_CLOSED)
        rim_height = (
            grasp[2] - TABLE_TOP[2] - SAUCEPAN_LID["thickness"] / 2
        )  # the lid's bottom above the table
        yield from expert.move(beside - [0.0, 0.0, LID_LIFT + rim_height - 0.005], down, 1.2, GRIPPER_CLOSED)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_OPEN)
        yield from expert.move(
            expert.ik.site_pose(expert.joints)[0] + [0.0, 0.0, 0.1], down, 1.0, GRIPPER_OPEN
        )

    def _unscrew(self, arm: str) -> Iterator[tuple]:
        expert = self.arms[arm]
        jar = self.world.object_position("jar")
        top = jar[2] + SHAPES["jar"].height / 2 + JAR_LID["height"]
        grasp = np.array([jar[0], jar[1], top - LID_GRIP_DEPTH])
        above = grasp + [0.0, 0.0, 0.1]
        turn = 2 * np.pi * TWIST_TURNS
        yield from expert.move(above, _yawed(arm, 0.0), 1.8, GRIPPER_OPEN)
        # wind the wrist up first, as a person turns the hand back before gripping: wrist 3's
        # +-360 degrees would not hold a turn and a quarter from wherever it happens to stand
        wound = self._wound_yaw(arm, turn)
        yield from self._turn(arm, lambda _: above, 0.0, wound, 1.5, GRIPPER_OPEN)
        yield from expert.move(grasp, _yawed(arm, wound), 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)

        def following_the_thread(turned: float) -> np.ndarray:
            return grasp + [0.0, 0.0, min(turned / (2 * np.pi) * THREAD_PITCH, THREAD_LENGTH)]

        # unscrewing turns the lid anticlockwise seen from above: the yaw grows
        yield from self._turn(arm, following_the_thread, wound, wound + turn, TWIST_SECONDS, GRIPPER_CLOSED)
        lifted = grasp + [0.0, 0.0, THREAD_LENGTH + LID_LIFT]
        yield from expert.move(lifted, _yawed(arm, wound + turn), 1.2, GRIPPER_CLOSED)

    def _turn(self, arm: str, position, yaw_from: float, yaw_to: float, seconds: float, grip: float):
        """The tool turned about the vertical from `yaw_from` to `yaw_to` step by step (a slerp would
        take the short way round), at `position(turned so far)`."""
        expert = self.arms[arm]
        steps = max(2, int(round(seconds * expert.style.speed * 20)))
        for i in range(1, steps + 1):
            s = 0.5 - 0.5 * np.cos(np.pi * i / steps)
            turned = (yaw_to - yaw_from) * s
            mat = _yawed(arm, yaw_from + turned)
            expert.joints = expert.ik.solve(expert.joints, position(turned), mat, iterations=5)
            yield expert.joints.copy(), grip

    def _wound_yaw(self, arm: str, turn: float) -> float:
        """The tool's yaw to start unscrewing from: wrist 3 then has `turn` of room ahead, with
        equal margins to its limits at both ends. Turning the tool-down frame by a yaw moves wrist 3
        by the same angle, one way or the other (measured here on the arm's own IK)."""
        expert = self.arms[arm]
        pos, _ = expert.ik.site_pose(expert.joints)
        q1 = expert.ik.solve(expert.joints, pos, _yawed(arm, 0.1), iterations=30)
        sign = -np.sign(q1[5] - expert.joints[5])  # +1: wrist 3 falls as the yaw grows
        margin = (2 * WRIST_LIMIT - turn) / 2
        start = sign * (WRIST_LIMIT - margin)  # wrist 3 then crosses to -start as the lid turns
        return float(sign * (expert.joints[5] - start))


def _yawed(arm: str, yaw: float) -> np.ndarray:
    """The tool pointing down, turned by `yaw` about the world's vertical."""
    return Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ TOOL_DOWN[arm]


def _nearest_turn(yaw: float) -> float:
    """The same grasp turned by half a turn is the same grasp: the one within +-90 degrees."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)
