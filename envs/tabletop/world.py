"""The dual-UR5e world with the tabletop objects: scene placement, the parked arm, lighting, the
overview camera, ball bookkeeping, and the ground truth the success predicates and labels read.

One arm acts; the other is parked folded back over its own base, out of the overview camera's
view. All 20 bowls and 3 cups (with their balls) are in the model; a scene moves the ones it uses
onto the table and parks the rest under it.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from ..common.features import other_arm
from ..common.world import GRIPPER_OPEN, TABLE_TOP, DualArmWorld
from .objects import CUP_HEIGHT, CUP_RADIUS, ObjectKind
from .scene import BALL_RADIUS, NUM_BALLS, WALL, scene_objects

OVERVIEW_CAMERA = {"overview": ((0.8, 0.0, 1.5), (-0.04, 0.0, 0.8))}  # above and in front of the table
# folded up and back over its own base: out of the camera's view and of the acting arm's way
PARKED_JOINTS = np.array([-np.pi / 2 - 0.47, -2.6, 2.4, -1.4, -1.59, 0.0])
PARKED_HEIGHT = 0.1  # unused objects wait under the table's back half, hidden by its top
SETTLE_STEPS = 5  # control steps for the balls to come to rest in their cups after placement
HIDDEN_GROUP = 5  # a geom group no camera of the world shows


@dataclass(frozen=True)
class Placement:
    kind: ObjectKind
    xy: tuple[float, float]
    yaw: float = 0.0


class TabletopWorld(DualArmWorld):
    extra_cameras = OVERVIEW_CAMERA

    def __init__(
        self,
        arm: str = "left",
        balls_per_cup: int = NUM_BALLS,
        freeze_unused: bool = True,
        ball_radius: float = BALL_RADIUS,
        **world_options,
    ) -> None:
        self.acting = arm
        self.balls_per_cup, self.freeze_unused, self.ball_radius = balls_per_cup, freeze_unused, ball_radius
        self.placements: list[Placement] = []
        super().__init__(**world_options)

    def _scene_objects(self) -> list:
        self.bowl_models, self.cup_models, self.ball_models = scene_objects(
            self.balls_per_cup, self.ball_radius
        )
        balls = [b for group in self.ball_models.values() for b in group]
        return [*self.bowl_models.values(), *self.cup_models.values(), *balls]

    def _load_model(self) -> None:
        super()._load_model()
        # MuJoCo applies `body_gravcomp` only if some body had it when compiled: a static bowl
        # (where it does nothing) gets it, so that `set_scene` can float the unused cups
        name = next(iter(self.bowl_models.values())).root_body
        self.model.worldbody.find(f".//body[@name='{name}']").set("gravcomp", "1")

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.mj_model
        self.body_id = {
            name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, model.root_body)
            for name, model in {**self.bowl_models, **self.cup_models}.items()
        }
        self.free_qpos = {}
        for name, model in self.cup_models.items():
            self.free_qpos[name] = self._qpos_address(model)
        self.ball_ids, self.ball_qpos = [], []
        for cup, balls in self.ball_models.items():
            for ball in balls:
                self.ball_ids.append(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, ball.root_body))
                self.ball_qpos.append((cup, self._qpos_address(ball)))
        self.ball_ids = np.array(self.ball_ids, dtype=int)
        self.ball_cup = np.array([cup for cup, _ in self.ball_qpos])
        self.cup_geoms = {
            cup: np.flatnonzero(
                np.isin(m.geom_bodyid, [self.body_id[cup], *self.ball_ids[self.ball_cup == cup]])
            )
            for cup in self.cup_models
        }
        self.bowl_geoms = {
            name: np.flatnonzero(m.geom_bodyid == self.body_id[name]) for name in self.bowl_models
        }
        if not hasattr(self, "contact_bits"):  # robosuite calls this on every reset: keep the compiled ones
            self.contact_bits = (m.geom_contype.copy(), m.geom_conaffinity.copy())
            self.geom_groups = m.geom_group.copy()

    def _qpos_address(self, model) -> tuple[int, int]:
        joint = mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_JOINT, model.joints[0])
        return int(self.mj_model.jnt_qposadr[joint]), int(self.mj_model.jnt_dofadr[joint])

    # --- scene ------------------------------------------------------------------------------
    def set_scene(self, placements: list[Placement]) -> None:
        """Move the scene's objects onto the table (cups upright with their balls), the rest under it."""
        m, d = self.mj_model, self.mj_data
        self.placements = list(placements)
        used = {p.kind.name: p for p in placements}
        for i, name in enumerate(self.bowl_models):
            body = self.body_id[name]
            if name in used:
                p = used[name]
                m.body_pos[body] = (*p.xy, TABLE_TOP[2])
                m.body_quat[body] = (np.cos(p.yaw / 2), 0, 0, np.sin(p.yaw / 2))
            else:
                m.body_pos[body] = (-0.35 + 0.08 * (i % 4), -0.3 + 0.15 * (i // 4), PARKED_HEIGHT)
            show_geoms(self, self.bowl_geoms[name], name in used)
        for i, (name, (qpos, qvel)) in enumerate(self.free_qpos.items()):
            p = used.get(name)
            xy = p.xy if p else (-0.3, -0.2 + 0.2 * i)  # on the floor under the table
            z = TABLE_TOP[2] + CUP_HEIGHT / 2 if p else PARKED_HEIGHT + CUP_HEIGHT / 2
            d.qpos[qpos : qpos + 7] = (*xy, z, 1.0, 0, 0, 0)
            d.qvel[qvel : qvel + 6] = 0
        for k, (cup, (qpos, qvel)) in enumerate(self.ball_qpos):
            layer, slot = divmod(k % self.balls_per_cup, 3)
            angle = 2 * np.pi * slot / 3 + layer * np.pi / 3
            centre = d.qpos[self.free_qpos[cup][0] : self.free_qpos[cup][0] + 3]
            offset = 0.55 * (CUP_RADIUS - WALL - self.ball_radius)
            d.qpos[qpos : qpos + 3] = centre + (
                offset * np.cos(angle),
                offset * np.sin(angle),
                -CUP_HEIGHT / 2 + WALL + self.ball_radius * (1 + 2.1 * layer) + 0.002,
            )
            d.qpos[qpos + 3 : qpos + 7] = (1.0, 0, 0, 0)
            d.qvel[qvel : qvel + 6] = 0
        for cup in self.cup_models:
            self._freeze(cup, self.freeze_unused and cup not in used)
        mujoco.mj_forward(m, d)

    def _freeze(self, cup: str, frozen: bool) -> None:
        """Take an unused cup and its balls out of the physics. They are most of the model's dofs;
        frozen, a control step costs half (scripts/bench_tabletop.py)."""
        bodies = [self.body_id[cup], *self.ball_ids[self.ball_cup == cup]]
        take_out_of_physics(self, bodies, self.cup_geoms[cup], frozen)

    def base_xy(self, arm: str | None = None) -> np.ndarray:
        """Where an arm (the acting one by default) stands, in the table plane."""
        return super().base_xy(arm or self.acting)

    def park_other_arm(self) -> None:
        other = other_arm(self.acting)
        robot = self.arm[other]
        robot.control(np.concatenate([PARKED_JOINTS, [GRIPPER_OPEN]]), policy_step=True)  # open its gripper
        self.hold_arm(other, PARKED_JOINTS)

    # --- ground truth -----------------------------------------------------------------------
    def object_position(self, name: str) -> np.ndarray:
        return self.mj_data.xpos[self.body_id[name]].copy()

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        body = self.body_id[name]
        return self.mj_data.xpos[body].copy(), self.mj_data.xmat[body].reshape(3, 3).copy()

    def object_poses(self) -> list[tuple[str, np.ndarray]]:
        """(name, xyz + quaternion wxyz) of every scene object, in placement order."""
        d = self.mj_data
        return [
            (
                p.kind.name,
                np.concatenate([d.xpos[self.body_id[p.kind.name]], d.xquat[self.body_id[p.kind.name]]]),
            )
            for p in self.placements
        ]

    def balls(self, cup: str) -> np.ndarray:
        """World positions of the balls that started in `cup`: (balls per cup, 3)."""
        return self.mj_data.xpos[self.ball_ids[self.ball_cup == cup]].copy()

    def balls_in_cup(self, cup: str) -> np.ndarray:
        """Which of `cup`'s balls are still inside it (in its own frame: within the wall and rim)."""
        pos, mat = self.object_pose(cup)
        local = (self.balls(cup) - pos) @ mat
        radial = np.linalg.norm(local[:, :2], axis=1)
        return (
            (radial < CUP_RADIUS)
            & (local[:, 2] > -CUP_HEIGHT / 2 - self.ball_radius)
            & (local[:, 2] < CUP_HEIGHT / 2)
        )

    def balls_left(self, cup: str) -> int:
        """How many of `cup`'s balls are outside it now."""
        return int((~self.balls_in_cup(cup)).sum())

    def bowls_holding(self, points: np.ndarray) -> list[str | None]:
        """For each point, the scene bowl it lies inside (within the walls, below the rim), or None."""
        found = []
        for point in points:
            inside = None
            for p in self.placements:
                if p.kind.kind != "bowl":
                    continue
                body = self.body_id[p.kind.name]
                local = (point - self.mj_data.xpos[body]) @ self.mj_data.xmat[body].reshape(3, 3)
                half = p.kind.half_width
                within = (
                    np.linalg.norm(local[:2]) < half
                    if p.kind.shape == "round"
                    else np.abs(local[:2]).max() < half
                )
                if within and -0.01 < local[2] < p.kind.height + WALL + self.ball_radius:
                    inside = p.kind.name
            found.append(inside)
        return found

    def nearest_object(self, point: np.ndarray, kind: str | None = None) -> str:
        """The scene object (of `kind`, if given) whose body origin is nearest to `point` in xy."""
        candidates = [p.kind.name for p in self.placements if kind is None or p.kind.kind == kind]
        return min(candidates, key=lambda n: float(np.linalg.norm(self.object_position(n)[:2] - point[:2])))

    def cup_lifted(self, cup: str, height: float = 0.05) -> bool:
        return bool(self.object_pose(cup)[0][2] - CUP_HEIGHT / 2 > TABLE_TOP[2] + height)

    def cup_held(self, cup: str) -> bool:
        """Both finger pads of the acting arm touch the cup."""
        return self.pads_touch(self.acting, self.body_id[cup])

    def cups(self) -> list[str]:
        return [p.kind.name for p in self.placements if p.kind.kind == "cup"]

    def kinds(self) -> list[ObjectKind]:
        return [p.kind for p in self.placements]

    # --- labels for the detector: boxes projected from the geometry -----------------------------
    def image_boxes(
        self, size: tuple[int, int], camera: str = "overview"
    ) -> list[tuple[int, float, float, float, float]]:
        """(class id, ymin, xmin, ymax, xmax) of each scene object in a (height, width) image of the
        camera, normalized to [0, 1], from the object's outline (rim and base circles, or corners)."""
        return [
            (p.kind.class_id, *project_box(self, size, camera, self.body_id[p.kind.name], outline(p.kind)))
            for p in self.placements
        ]


def project_box(
    world: DualArmWorld, size: tuple[int, int], camera: str, body: int, points: np.ndarray
) -> tuple[float, float, float, float]:
    """The normalized (ymin, xmin, ymax, xmax) box around `points` (in `body`'s frame) as `camera`
    sees them in a (height, width) image."""
    height, width = size
    m, d = world.mj_model, world.mj_data
    cam = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, world.camera_ids[camera])
    cam_pos, cam_mat = d.cam_xpos[cam], d.cam_xmat[cam].reshape(3, 3)
    focal = 0.5 * height / np.tan(np.radians(m.cam_fovy[cam]) / 2)
    world_points = points @ d.xmat[body].reshape(3, 3).T + d.xpos[body]
    local = (world_points - cam_pos) @ cam_mat  # camera frame: x right, y up, looking along -z
    u = width / 2 + focal * local[:, 0] / -local[:, 2]
    v = height / 2 - focal * local[:, 1] / -local[:, 2]
    ymin, ymax = np.clip([v.min() / height, v.max() / height], 0, 1)
    xmin, xmax = np.clip([u.min() / width, u.max() / width], 0, 1)
    return float(ymin), float(xmin), float(ymax), float(xmax)


def show_geoms(world: DualArmWorld, geoms: np.ndarray, visible: bool) -> None:
    """Hide parked objects from the cameras too: the software renderer's cost is per triangle
    (a 144x256 overview frame: 48 ms with them, 30 ms without). `world` keeps the compiled
    `geom_groups`."""
    world.mj_model.geom_group[geoms] = world.geom_groups[geoms] if visible else HIDDEN_GROUP


def take_out_of_physics(world: DualArmWorld, bodies, geoms: np.ndarray, out: bool) -> None:
    """Bodies without gravity and geoms without contacts, hidden from the cameras (`out`), or back
    as compiled (`world.contact_bits`, `world.geom_groups`)."""
    m = world.mj_model
    m.body_gravcomp[bodies] = 1.0 if out else 0.0
    contype, conaffinity = world.contact_bits
    m.geom_contype[geoms] = 0 if out else contype[geoms]
    m.geom_conaffinity[geoms] = 0 if out else conaffinity[geoms]
    show_geoms(world, geoms, not out)


def outline(kind: ObjectKind) -> np.ndarray:
    """Points on an object's outer surface in its body frame (cups: centred; bowls: base at z=0)."""
    z0, z1 = (-CUP_HEIGHT / 2, CUP_HEIGHT / 2) if kind.kind == "cup" else (0.0, kind.height + WALL)
    r = kind.half_width
    if kind.kind == "bowl" and kind.shape == "square":
        return prism_outline(z0, z1, half_extents=(r, r))
    return prism_outline(z0, z1, radius=r)


def prism_outline(
    z0: float,
    z1: float,
    radius: float = 0.0,
    half_extents: tuple[float, float] = (0.0, 0.0),
    points: int = 16,
) -> np.ndarray:
    """Points on the rims at heights `z0` and `z1` of an upright cylinder of `radius`, or of a box
    of `half_extents` (its corners)."""
    if radius:
        angles = np.linspace(0, 2 * np.pi, points, endpoint=False)
        ring = radius * np.column_stack([np.cos(angles), np.sin(angles)])
    else:
        ring = np.array([[sx * half_extents[0], sy * half_extents[1]] for sx in (-1, 1) for sy in (-1, 1)])
    return np.vstack([np.column_stack([ring, np.full(len(ring), z)]) for z in (z0, z1)])
