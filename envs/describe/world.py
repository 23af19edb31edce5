"""The dual-UR5e world with the describe objects: both arms may act, scenes paint and place the
objects, the jar's lid unscrews, and the ground truth the experts and the success predicates read.

All ten objects (and the saucepan's lid and the pouring balls) are in the model; a scene places the
ones it uses and parks the rest under the table, out of the physics and out of sight, as the
tabletop world does.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..common.features import ARMS
from ..common.world import TABLE_TOP, DualArmWorld
from ..tabletop.expert import ready_joints
from ..tabletop.scene import BALL_RADIUS, NUM_BALLS, make_balls
from ..tabletop.world import OVERVIEW_CAMERA, PARKED_HEIGHT, prism_outline, project_box, take_out_of_physics
from .language import OBJECTS
from .models import (
    SAUCEPAN_LID,
    THREAD_LENGTH,
    add_jar_lid,
    make_object,
    make_saucepan_lid,
)
from .objects import RGBA, STATIC, VARIANTS

LID_RGBA = (0.75, 0.75, 0.78, 1.0)  # metal, whatever the jar's colour
# the tools wait 32 cm apart (at 0.35 m of reach the tool cannot point level), above the tallest
# object (the bottle's neck is 19 cm high)
READY_REACH, READY_HEIGHT = 0.4, 0.3


@dataclass(frozen=True)
class Placement:
    kind: str  # one of OBJECTS
    colour: str
    xy: tuple[float, float]
    yaw: float = 0.0


class DescribeWorld(DualArmWorld):
    extra_cameras = OVERVIEW_CAMERA

    def __init__(self, objects: str = "known", **world_options) -> None:
        self.shapes = VARIANTS[objects]  # the objects' geometry: known, or their novel variants
        self.placements: list[Placement] = []
        super().__init__(**world_options)

    # --- model ------------------------------------------------------------------------------
    def _scene_objects(self) -> list:
        self.object_models = {kind: make_object(kind, self.shapes[kind]) for kind in OBJECTS}
        self.saucepan_lid_model = make_saucepan_lid()
        self.ball_models = make_balls("pour", NUM_BALLS)  # moved into whichever object pours
        return [*self.object_models.values(), self.saucepan_lid_model, *self.ball_models]

    def _load_model(self) -> None:
        super()._load_model()
        worldbody = self.model.worldbody
        jar = self.object_models["jar"].root_body
        add_jar_lid(worldbody, self.model.equality, jar, self.shapes["jar"].height, LID_RGBA)
        # MuJoCo applies `body_gravcomp` only if some body had it when compiled: a static bowl
        # (where it does nothing) gets it, so that parked objects can float out of the physics
        name = self.object_models["round bowl"].root_body
        worldbody.find(f".//body[@name='{name}']").set("gravcomp", "1")

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.mj_model
        bodies = {kind: model.root_body for kind, model in self.object_models.items()}
        bodies["saucepan_lid"] = self.saucepan_lid_model.root_body
        self.body_id = {k: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for k, b in bodies.items()}
        self.body_id["jar_lid"] = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "jar_lid")
        self.free_qpos = {
            k: self._joint_address(model.joints[0])
            for k, model in [*self.object_models.items(), ("saucepan_lid", self.saucepan_lid_model)]
            if k not in STATIC
        }
        self.ball_ids = np.array(
            [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b.root_body) for b in self.ball_models]
        )
        self.ball_qpos = [self._joint_address(b.joints[0]) for b in self.ball_models]
        self.lid_turn = self._joint_address("jar_lid_turn")
        self.lid_rise = self._joint_address("jar_lid_rise")
        self.thread = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_EQUALITY, "thread")
        self.object_geoms = {k: np.flatnonzero(m.geom_bodyid == b) for k, b in self.body_id.items()}
        if not hasattr(self, "contact_bits"):  # robosuite calls this on every reset: keep the compiled ones
            self.contact_bits = (m.geom_contype.copy(), m.geom_conaffinity.copy())
            self.geom_groups = m.geom_group.copy()

    def _joint_address(self, joint: str) -> tuple[int, int]:
        j = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_JOINT, joint)
        return int(self.mj_model.jnt_qposadr[j]), int(self.mj_model.jnt_dofadr[j])

    # --- scene ------------------------------------------------------------------------------
    def set_scene(self, placements: list[Placement], pour_from: str | None = None) -> None:
        """Paint and place the scene's objects (the jar's lid screwed on, the saucepan's on its rim),
        park the rest under the table; with `pour_from`, the balls start in that object (a jar
        without its lid)."""
        m, d = self.mj_model, self.mj_data
        self.placements = list(placements)
        used = {p.kind: p for p in placements}
        for i, kind in enumerate(OBJECTS):
            p = used.get(kind)
            parked = (-0.3 + 0.1 * (i % 4), -0.3 + 0.2 * (i // 4), PARKED_HEIGHT)
            if kind in STATIC:
                m.body_pos[self.body_id[kind]] = (*p.xy, TABLE_TOP[2]) if p else parked
                m.body_quat[self.body_id[kind]] = _yaw_quat(p.yaw if p else 0.0)
            else:
                z = TABLE_TOP[2] + self.shapes[kind].height / 2
                self._set_free(kind, (*p.xy, z) if p else parked, p.yaw if p else 0.0)
            if p:
                m.geom_rgba[self.object_geoms[kind]] = RGBA[p.colour]
            self._park(kind, p is None)
        saucepan = used.get("saucepan")
        lid_z = TABLE_TOP[2] + self.shapes["saucepan"].height + SAUCEPAN_LID["thickness"] / 2
        self._set_free("saucepan_lid", (*saucepan.xy, lid_z) if saucepan else (0.3, 0.3, PARKED_HEIGHT), 0.0)
        self._park("saucepan_lid", saucepan is None)
        d.qpos[self.lid_turn[0]] = d.qpos[self.lid_rise[0]] = 0.0
        d.qvel[self.lid_turn[1]] = d.qvel[self.lid_rise[1]] = 0.0
        d.eq_active[self.thread] = 1
        self._park("jar_lid", "jar" not in used or pour_from == "jar")  # an open jar pours
        self._place_balls(pour_from)
        mujoco.mj_forward(m, d)

    def _set_free(self, name: str, xyz: tuple, yaw: float) -> None:
        qpos, qvel = self.free_qpos[name]
        self.mj_data.qpos[qpos : qpos + 7] = (*xyz, *_yaw_quat(yaw))
        self.mj_data.qvel[qvel : qvel + 6] = 0

    def _place_balls(self, container: str | None) -> None:
        """The pouring balls in a loose pile inside `container` (which stands upright), or parked."""
        d = self.mj_data
        for k, (qpos, qvel) in enumerate(self.ball_qpos):
            if container is None:
                d.qpos[qpos : qpos + 3] = (0.35, -0.3 + 0.04 * k, PARKED_HEIGHT)
            else:
                layer, slot = divmod(k, 3)
                angle = 2 * np.pi * slot / 3 + layer * np.pi / 3
                base = d.qpos[self.free_qpos[container][0] : self.free_qpos[container][0] + 3]
                offset = 0.35 * self.shapes[container].radius
                d.qpos[qpos : qpos + 3] = base + (
                    offset * np.cos(angle),
                    offset * np.sin(angle),
                    -self.shapes[container].height / 2 + 0.02 + 0.018 * layer,
                )
            d.qpos[qpos + 3 : qpos + 7] = (1.0, 0, 0, 0)
            d.qvel[qvel : qvel + 6] = 0
        balls_geoms = np.flatnonzero(np.isin(self.mj_model.geom_bodyid, self.ball_ids))
        take_out_of_physics(self, self.ball_ids, balls_geoms, container is None)

    def _park(self, name: str, parked: bool) -> None:
        take_out_of_physics(self, [self.body_id[name]], self.object_geoms[name], parked)

    def set_ready(self) -> None:
        """Both arms waiting over their own side of the table, tools pointing down (at the tabletop's
        ready pose the two tools meet 12 cm apart over the table's centre; with the tools pointing
        at each other this close to the base, each arm's wrist touched its upper arm, and moves
        from there folded the wrist into the arm)."""
        for arm in ARMS:
            self.set_arm_joints(arm, ready_joints(self, arm, READY_REACH, READY_HEIGHT, down=True))

    # --- stepping ---------------------------------------------------------------------------
    def act(self, joints: np.ndarray, grippers: np.ndarray) -> None:
        super().act(joints, grippers)
        if self.mj_data.eq_active[self.thread] and self.lid_height() > THREAD_LENGTH:
            self.mj_data.eq_active[self.thread] = 0  # the thread has run out: the lid lifts off

    # --- ground truth -----------------------------------------------------------------------
    def object_position(self, name: str) -> np.ndarray:
        return self.mj_data.xpos[self.body_id[name]].copy()

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self.body_id[name]
        return self.mj_data.xpos[body].copy(), self.mj_data.xmat[body].reshape(3, 3).copy()

    def balls_inside(self, kind: str) -> np.ndarray:
        """Which pouring balls lie inside `kind` (a container, or a bowl): in its frame, within its
        wall and below its rim."""
        pos, mat = self.object_pose(kind)
        local = (self.mj_data.xpos[self.ball_ids] - pos) @ mat
        shape = self.shapes[kind]
        bottom = 0.0 if kind in STATIC else -shape.height / 2  # bowls stand on their base's origin
        if shape.radius:
            within = np.linalg.norm(local[:, :2], axis=1) < shape.radius
        else:
            within = (np.abs(local[:, 0]) < shape.half_width) & (np.abs(local[:, 1]) < shape.half_depth)
        return within & (local[:, 2] > bottom - BALL_RADIUS) & (local[:, 2] < bottom + shape.height)

    def balls_left(self, kind: str) -> int:
        """How many of the pouring balls are outside `kind` now (the tabletop pour watches it)."""
        return int((~self.balls_inside(kind)).sum())

    def lid_turned(self) -> float:
        """How far the jar's lid has turned on its thread (rad, unscrewing positive)."""
        return float(self.mj_data.qpos[self.lid_turn[0]])

    def lid_height(self) -> float:
        """How far the jar's lid has risen off its seat (m)."""
        return float(self.mj_data.qpos[self.lid_rise[0]])

    def thread_engaged(self) -> bool:
        return bool(self.mj_data.eq_active[self.thread])

    def held_by(self, arm: str, name: str) -> bool:
        """Both finger pads of `arm` touch `name` (an object, or a lid; a jar's own lid is part of
        the jar while it is screwed on)."""
        bodies = [self.body_id[name]]
        if name == "jar" and self.thread_engaged():
            bodies.append(self.body_id["jar_lid"])
        return self.pads_touch(arm, bodies)

    def poses(self, names: list[str]) -> np.ndarray:
        """(len(names), 7): xyz + quaternion wxyz of each named body."""
        ids = [self.body_id[n] for n in names]
        return np.concatenate([self.mj_data.xpos[ids], self.mj_data.xquat[ids]], axis=1)

    def image_boxes(self, size: tuple[int, int], camera: str = "overview") -> list[tuple[float, ...]]:
        """(class id, ymin, xmin, ymax, xmax) of each scene object, class ids 1..10 in `OBJECTS`
        order, the box normalized to the (height, width) image (see the tabletop world's)."""
        boxes = []
        for p in self.placements:
            shape = self.shapes[p.kind]
            z0 = 0.0 if p.kind in STATIC else -shape.height / 2  # static objects stand on their origin
            points = prism_outline(
                z0, z0 + shape.height, radius=shape.radius, half_extents=(shape.half_width, shape.half_depth)
            )
            box = project_box(self, size, camera, self.body_id[p.kind], points)
            boxes.append((OBJECTS.index(p.kind) + 1, *box))
        return boxes


def _yaw_quat(yaw: float) -> tuple[float, float, float, float]:
    return (float(np.cos(yaw / 2)), 0.0, 0.0, float(np.sin(yaw / 2)))
