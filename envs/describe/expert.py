"""The describe suite's scripted demonstrators: both arms, one control step at a time.

Each arm moves with the tabletop expert's motion primitives (cosine-profiled Cartesian moves through
the arm's IK, with a person's variation in speed and grasp); while one arm moves, the other holds
where it is. So far the twist: one arm holds the jar with a side grasp, the other grasps the lid
from above and unscrews it, then lifts it off.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from ..common.features import ARMS, other_arm
from ..common.world import GRIPPER_CLOSED, GRIPPER_OPEN, TABLE_TOP, TOOL_DOWN
from ..tabletop.expert import CLOSE_STEPS, GRASP_HEIGHT, LIFT, TabletopExpert, raised_elbow, side_grasp_frame
from ..tabletop.objects import APPROACH
from .models import JAR_LID, SAUCEPAN_LID, THREAD_LENGTH, THREAD_PITCH
from .world import DescribeWorld

APPROACH_SECONDS = 1.8
WRIST_LIMIT = 2 * np.pi  # the UR5e's wrist 3 turns +-360 degrees
TWIST_TURNS = 1.25  # the thread frees the lid after one turn; a person turns on a little
TWIST_SECONDS = 3.0
LID_LIFT = 0.12
LID_GRIP_DEPTH = 0.012  # tool centre below the lid's top: the pads close on its rim
KNOB_GRIP_DEPTH = 0.012  # tool centre below the saucepan lid's knob top
TOP_GRIP_DEPTH = 0.025  # tool centre below a held object's top in a grasp from above
PICK_LIFT = 0.15
HAND_OVER_HEIGHT = 0.25  # m above the table: the held object's centre where it changes hands
TAKE_BACK = 0.12  # m the taker draws the object back towards itself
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

    def _approach(self, arm: str, pos: np.ndarray, mat: np.ndarray, grip: float, wrist: float | None = None):
        """To the tool pose (`pos`, `mat`) through joint space, elbow up, wrist 3 on the turn nearest
        where it is, or at `wrist` (the tool then turned about its axis: for a grasp whose yaw does
        not matter). An arm starting anywhere reaches the same configuration, from which the task's
        Cartesian moves are short and well-conditioned."""
        expert = self.arms[arm]
        prefer = raised_elbow(self.world, arm)
        q = expert.ik.solve_global(
            pos, mat, lambda q: prefer(q) + 0.1 * np.abs(q[:5] - expert.joints[:5]).sum()
        )
        if q is None:
            raise RuntimeError(f"the {arm} arm cannot reach {np.round(pos, 3)} with the tool as asked")
        if wrist is None:
            q[5] += 2 * np.pi * np.round((expert.joints[5] - q[5]) / (2 * np.pi))  # a whole turn apart
        else:
            q[5] = wrist
        yield from expert.move_joints(q, APPROACH_SECONDS, grip)

    def _side_grasp(self, arm: str, kind: str, height: float) -> Iterator[tuple]:
        """Approach `kind` horizontally from `arm`'s base and close on it at `height` above the table."""
        yield from self._side_grasp_at(
            arm, np.array([*self.world.object_position(kind)[:2], TABLE_TOP[2] + height])
        )

    def twist(self, holder: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`holder` holds the jar; the other arm unscrews its lid and lifts it off."""
        twister = other_arm(holder)
        yield from self._steps(holder, self._side_grasp(holder, "jar", 0.5 * self.world.shapes["jar"].height))
        yield from self._steps(twister, self._unscrew(twister))

    def pick(self, arm: str, kind: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` grasps `kind` from above, fingers across its narrow side, and lifts it."""
        yield from self._steps(arm, self._pick(arm, kind))

    def _pick(self, arm: str, kind: str) -> Iterator[tuple]:
        expert = self.arms[arm]
        pos, mat = self.world.object_pose(kind)
        top = pos[2] + self.world.shapes[kind].height / 2
        grasp = np.array([pos[0], pos[1], top - TOP_GRIP_DEPTH + expert.style.grasp_dz])
        # the grasp turns with the object; the fingers close along the tool's x: across a box's
        # narrow side and across a mug's handle line (their local y)
        yaw = _yaw_of(mat) + (np.pi / 2 if kind in ("box", "mug") else 0.0)
        frame = _yawed(arm, _nearest_turn(yaw))
        yield from self._approach(arm, grasp + [0.0, 0.0, 0.1], frame, GRIPPER_OPEN)
        yield from expert.move(grasp, frame, 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)
        yield from expert.move(grasp + [0.0, 0.0, PICK_LIFT], frame, 1.2, GRIPPER_CLOSED)

    def exchange(self, giver: str, kind: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`giver` picks `kind` up and holds it out over the table's centre; the other arm takes it
        with a side grasp at its middle, below the giver's fingers (lower, a solid object pivots
        about the two pads and tips over), the giver lets go and draws back."""
        taker = other_arm(giver)
        yield from self._steps(giver, self._pick(giver, kind))
        given = self.arms[giver]
        hand_over = np.array([0.0, 0.0, TABLE_TOP[2] + HAND_OVER_HEIGHT])
        frame = given.ik.site_pose(given.joints)[1]
        tool_above_centre = hand_over + [0.0, 0.0, self.world.shapes[kind].height / 2 - TOP_GRIP_DEPTH]
        yield from self._steps(giver, given.move(tool_above_centre, frame, 1.5, GRIPPER_CLOSED))
        low = hand_over
        yield from self._steps(taker, self._side_grasp_at(taker, low))
        yield from self._steps(giver, given.hold(CLOSE_STEPS, GRIPPER_OPEN))
        yield from self._steps(
            giver, given.move(tool_above_centre + [0.0, 0.0, 0.08], frame, 1.0, GRIPPER_OPEN)
        )
        taken = self.arms[taker]
        back = (taken.base_xy - low[:2]) / np.linalg.norm(taken.base_xy - low[:2])
        yield from self._steps(
            taker,
            taken.move(
                low + [*(TAKE_BACK * back), 0.0], taken.ik.site_pose(taken.joints)[1], 1.2, GRIPPER_CLOSED
            ),
        )

    def _side_grasp_at(self, arm: str, grasp: np.ndarray) -> Iterator[tuple]:
        """Approach the point `grasp` horizontally from `arm`'s base and close there."""
        expert = self.arms[arm]
        direction = (grasp[:2] - expert.base_xy) / np.linalg.norm(grasp[:2] - expert.base_xy)
        frame = side_grasp_frame(direction)
        pre = grasp - APPROACH * np.array([*direction, 0.0])
        yield from self._approach(arm, pre, frame, GRIPPER_OPEN)
        yield from expert.move(grasp, frame, 1.0, GRIPPER_OPEN)
        yield from expert.hold(CLOSE_STEPS, GRIPPER_CLOSED)

    def pour(self, arm: str, kind: str, bowl: str, amount: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` picks `kind` (holding the balls) with the tabletop expert's side grasp and pours
        "little" or "everything" into `bowl` as that expert does."""
        expert = self.arms[arm]
        shapes = self.world.shapes
        held, target = _Named(kind, shapes[kind].height), _Named(bowl, shapes[bowl].height)
        yield from self._steps(arm, self._side_grasp(arm, kind, GRASP_HEIGHT))
        yield from self._steps(arm, expert.move(*_lifted(expert), 1.0, GRIPPER_CLOSED))
        yield from self._steps(arm, expert.pour(held, target, amount))

    def open(self, arm: str) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """`arm` lifts the saucepan's lid off by its knob and puts it down beside the pan, on its
        own side of the table."""
        yield from self._steps(arm, self._lift_lid_off(arm))

    def _lift_lid_off(self, arm: str) -> Iterator[tuple]:
        expert = self.arms[arm]
        knob = self.world.object_position("saucepan_lid")[:2]
        lid_top = self.world.object_position("saucepan_lid")[2] + SAUCEPAN_LID["thickness"] / 2
        grasp = np.array([*knob, lid_top + SAUCEPAN_LID["knob_height"] - KNOB_GRIP_DEPTH])
        # the grasp turns with the pan, whose handle points away from the arm when square to it
        away = knob - expert.base_xy
        turned = _yaw_of(self.world.object_pose("saucepan")[1]) - np.arctan2(away[1], away[0])
        down = _yawed(arm, _nearest_turn(turned))
        yield from self._approach(arm, grasp + [0.0, 0.0, 0.1], down, GRIPPER_OPEN)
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
        top = jar[2] + self.world.shapes["jar"].height / 2 + JAR_LID["height"]
        grasp = np.array([jar[0], jar[1], top - LID_GRIP_DEPTH])
        above = grasp + [0.0, 0.0, 0.1]
        turn = 2 * np.pi * TWIST_TURNS
        # the wrist wound up first, as a person turns the hand back before gripping: wrist 3's
        # +-360 degrees then hold the whole turn, with equal margins at both ends
        sign = self._wrist_sign(arm, above)
        start = sign * (WRIST_LIMIT - (2 * WRIST_LIMIT - turn) / 2)
        yield from self._approach(arm, above, _yawed(arm, 0.0), GRIPPER_OPEN, wrist=start)
        wound = _tool_yaw(expert.ik.site_pose(expert.joints)[1], arm)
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

    def _wrist_sign(self, arm: str, pos: np.ndarray) -> float:
        """+1 if wrist 3 falls as the tool-down frame's yaw grows at `pos` (so unscrewing, which
        grows the yaw, runs wrist 3 from its upper limit down), -1 if it rises."""
        ik = self.arms[arm].ik
        q0 = ik.solve_global(pos, _yawed(arm, 0.0), raised_elbow(self.world, arm))
        q1 = ik.solve(q0, pos, _yawed(arm, 0.1), iterations=30)
        return float(-np.sign(q1[5] - q0[5]))


def _yawed(arm: str, yaw: float) -> np.ndarray:
    """The tool pointing down, turned by `yaw` about the world's vertical."""
    return Rotation.from_rotvec([0.0, 0.0, yaw]).as_matrix() @ TOOL_DOWN[arm]


@dataclass(frozen=True)
class _Named:
    """What the tabletop expert's pour reads of an object: its name in the world and its height."""

    name: str
    height: float


def _lifted(expert: TabletopExpert) -> tuple[np.ndarray, np.ndarray]:
    pos, mat = expert.ik.site_pose(expert.joints)
    return pos + [0.0, 0.0, LIFT], mat


def _yaw_of(mat: np.ndarray) -> float:
    """An upright object's yaw about the vertical, from its rotation matrix."""
    return float(np.arctan2(mat[1, 0], mat[0, 0]))


def _tool_yaw(mat: np.ndarray, arm: str) -> float:
    """The yaw about the vertical that turns the tool-down frame into `mat`."""
    turned = mat @ TOOL_DOWN[arm].T
    return float(np.arctan2(turned[1, 0], turned[0, 0]))


def _nearest_turn(yaw: float) -> float:
    """The same grasp turned by half a turn is the same grasp: the one within +-90 degrees."""
    return float((yaw + np.pi / 2) % np.pi - np.pi / 2)
