"""The dual-UR5e world: two UR5e arms with Robotiq 85 grippers facing each other across a table.

Every robot suite builds on `DualArmWorld` and adds its objects. The arms take absolute joint
position targets through robosuite's JOINT_POSITION controller (a composite config, as robosuite
1.5 requires); the scripted experts turn Cartesian commands into joint targets with `ArmIK`.
Joint control, not OSC: `scripts/bench_insertion.py` measures both on this machine.

Readings are those of the real setup: joint positions and gripper openings, TCP poses, wrist
force/torque from the F/T sensor site of each gripper mount (zeroed with `zero_wrench`, as a real
sensor is zeroed once the load hangs from it), fingertip tactile arrays and camera images.
External wrenches (a person's hand, a clamp) are applied to bodies through `push`, and constant
offsets can be added to the wrench or joint readings, for disturbance tests.
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable

import mujoco
import numpy as np
import robosuite.utils.transform_utils as T
from robosuite.controllers import load_part_controller_config
from robosuite.environments.manipulation.two_arm_env import TwoArmEnv
from robosuite.models.arenas import TableArena
from robosuite.models.tasks import ManipulationTask

from .features import ARMS
from .ik import ArmIK
from .tactile import GripperTactile

TABLE_SIZE = (0.8, 0.8, 0.05)
TABLE_TOP = np.array([0.0, 0.0, 0.8])
# the tool pointing straight down, fingers closing along world x
TOOL_DOWN = {
    "left": np.array([[-1.0, 0, 0], [0, 1, 0], [0, 0, -1]]),
    "right": np.array([[1.0, 0, 0], [0, -1, 0], [0, 0, -1]]),
}
CAMERAS = {"agentview": "agentview", "wrist_left": "robot0_eye_in_hand", "wrist_right": "robot1_eye_in_hand"}
OVERVIEW = {"pos": (0.95, 0.0, 1.45), "target": (0.0, 0.0, 0.85)}  # in front of the table, between the arms
# with collision geoms only, frames render 5x faster; they get the colours of their visual twins
ROBOT_COLOURS = {"gripper": (0.15, 0.15, 0.17, 1.0), "arm": (0.78, 0.8, 0.82, 1.0)}
TABLE_COLOUR = (0.72, 0.66, 0.56, 1.0)
GRIPPER_OPEN, GRIPPER_CLOSED = -1.0, 1.0


def gripper_command(values: np.ndarray | float) -> np.ndarray:
    """A policy's gripper outputs as the worlds execute (and the experts record) them: closed where
    the output is positive, open elsewhere."""
    return np.where(np.asarray(values) > 0, GRIPPER_CLOSED, GRIPPER_OPEN)


def executed_arm_action(action: np.ndarray, joints: int) -> np.ndarray:
    """An action of `joints` joint targets then gripper outputs, as the worlds carry it out: the
    joints as given, each gripper open or closed (`gripper_command`)."""
    action = np.asarray(action, dtype=np.float32).reshape(-1)
    return np.concatenate([action[:joints], gripper_command(action[joints:])]).astype(np.float32)


DEFAULT_LIGHT = {"diffuse": (0.8, 0.8, 0.8), "ambient": (0.1, 0.1, 0.1)}  # from robosuite's direction
JOINT_KP = 150  # stiffer than robosuite's default 50 so a carried load stays on its path
HOLD_KP, HOLD_KD = 150.0, 20.0  # the joint PD that keeps a held (parked) arm in place

Wrench = Callable[
    [mujoco.MjModel, mujoco.MjData], np.ndarray
]  # returns (6,) force + torque in the world frame


def quat_wxyz(mat: np.ndarray) -> np.ndarray:
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.asarray(mat, dtype=np.float64).reshape(-1))
    return quat


TOOL_DOWN_QUAT = {a: quat_wxyz(m) for a, m in TOOL_DOWN.items()}


def look_at(pos, target) -> np.ndarray:
    """A MuJoCo camera quaternion (wxyz) looking from `pos` at `target`, world z up."""
    back = np.asarray(pos, float) - np.asarray(target, float)
    back /= np.linalg.norm(back)
    right = np.cross((0.0, 0.0, 1.0), back)
    right /= np.linalg.norm(right)
    return quat_wxyz(np.column_stack([right, np.cross(back, right), back]))


def joint_controller_config(kp: float = JOINT_KP) -> dict:
    part = load_part_controller_config(default_controller="JOINT_POSITION")
    part.update(input_type="absolute", kp=kp, gripper={"type": "GRIP"})
    return {"type": "BASIC", "body_parts": {"right": part}}


class DualArmWorld(TwoArmEnv):
    """The shared scene; subclasses add objects (`_scene_objects`) and place them (`_place_objects`),
    and may add fixed cameras of their own (`extra_cameras`: name -> (position, point looked at))."""

    extra_cameras: dict[str, tuple[tuple, tuple]] = {}

    def __init__(
        self,
        cameras: dict[str, tuple[int, int]] | None = None,
        control_freq: int = 20,
        controller_config: dict | None = None,
        reflections: bool = False,
        visual_meshes: bool = False,
        gripper: str = "default",
    ) -> None:
        self.camera_sizes = dict(cameras or {})
        known = {**CAMERAS, **{name: name for name in self.extra_cameras}}
        unknown = set(self.camera_sizes) - set(known)
        if unknown:
            raise ValueError(f"unknown camera(s) {sorted(unknown)}; known: {sorted(known)}")
        self.camera_ids = known
        self.reflections = reflections
        self.visual_meshes = visual_meshes
        self._pushes: dict[str, tuple[int, Wrench]] = {}
        self._held: dict[str, np.ndarray] = {}
        self.wrench_offset = np.zeros(12)
        self.joint_offset = np.zeros(14)
        self._wrench_bias = np.zeros(12)
        self._renderers: dict[tuple[int, int], mujoco.Renderer] = {}
        super().__init__(
            robots=["UR5e", "UR5e"],
            env_configuration="opposed",
            controller_configs=controller_config or joint_controller_config(),
            gripper_types=gripper,  # "default" = each arm's own (Robotiq 85 on the UR5e)
            use_camera_obs=False,
            has_renderer=False,
            has_offscreen_renderer=False,
            control_freq=control_freq,
            horizon=10**9,
            ignore_done=True,
            hard_reset=False,
        )

    # --- robosuite hooks -------------------------------------------------------------------
    def _scene_objects(self) -> list:
        return []

    def _place_objects(self, rng: np.random.Generator) -> None:
        """Set object poses (and arm joints) for a new episode."""

    def _load_model(self) -> None:
        super()._load_model()
        for robot, yaw in zip(self.robots, (np.pi / 2, -np.pi / 2), strict=True):
            rot = np.array((0, 0, yaw))
            xpos = T.euler2mat(rot) @ np.array(robot.robot_model.base_xpos_offset["table"](TABLE_SIZE[0]))
            robot.robot_model.set_base_xpos(xpos)
            robot.robot_model.set_base_ori(rot)
        arena = TableArena(table_full_size=TABLE_SIZE, table_offset=TABLE_TOP)
        arena.set_origin([0, 0, 0])
        arena.set_camera("agentview", OVERVIEW["pos"], look_at(OVERVIEW["pos"], OVERVIEW["target"]))
        for name, (pos, target) in self.extra_cameras.items():
            arena.set_camera(name, pos, look_at(pos, target))
        self.model = ManipulationTask(
            mujoco_arena=arena,
            mujoco_robots=[r.robot_model for r in self.robots],
            mujoco_objects=self._scene_objects() or None,
        )

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.sim.model._model
        self.mj_model, self.mj_data = m, self.sim.data._data
        self.arm = dict(zip(ARMS, self.robots, strict=True))
        self.site_id = {a: r.eef_site_id["right"] for a, r in self.arm.items()}
        self.ik = {
            a: ArmIK(m, self.site_id[a], r._ref_joint_pos_indexes, r._ref_joint_vel_indexes)
            for a, r in self.arm.items()
        }
        self.ft_site = {
            a: m.sensor_objid[m.sensor(r.gripper["right"].important_sensors["force_ee"]).id]
            for a, r in self.arm.items()
        }
        self.pad_geoms = {}
        for a, r in self.arm.items():
            g = r.gripper["right"]
            names = g.important_geoms["left_fingerpad"] + g.important_geoms["right_fingerpad"]
            self.pad_geoms[a] = tuple(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names)
        self.tactile = {a: GripperTactile(m, self.pad_geoms[a], self.control_timestep) for a in ARMS}
        if not hasattr(self, "compiled_light"):  # robosuite calls this on every reset: keep the compiled one
            self.compiled_light_dir = m.light_dir.copy()
        self._scene_option = mujoco.MjvOption()
        if not self.visual_meshes:
            self._scene_option.geomgroup[:] = 0
            self._scene_option.geomgroup[0] = 1
            self._colour_collision_geoms()

    def _colour_collision_geoms(self) -> None:
        """Give collision geoms the colours a viewer expects, so the fast rendering keeps them."""
        m = self.mj_model
        names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, i) or "" for i in range(m.ngeom)]
        index = {n: i for i, n in enumerate(names) if n}
        for i, name in enumerate(names):
            if m.geom_group[i] != 0:
                continue
            twin = index.get(name + "_visual", index.get(name + "_vis"))
            if twin is not None:  # robosuite objects: collision geom + a visual duplicate
                m.geom_rgba[i] = m.geom_rgba[twin]
            elif name.startswith(("gripper", "robot0_gripper", "robot1_gripper")):
                m.geom_rgba[i] = ROBOT_COLOURS["gripper"]
            elif name.startswith(("robot", "mount", "fixed_mount")):
                m.geom_rgba[i] = ROBOT_COLOURS["arm"]
            elif name == "table_collision":
                m.geom_rgba[i] = TABLE_COLOUR

    def _setup_observables(self) -> OrderedDict:
        return OrderedDict()  # readings come from `observe`; robosuite's observables would cost time

    def _reset_internal(self) -> None:
        super()._reset_internal()
        self._pushes.clear()
        self._held.clear()

    def _pre_action(self, action, policy_step=False) -> None:
        d, cutoff = self.mj_data, 0
        for arm, robot in self.arm.items():
            if arm in self._held:  # gravity torque + a joint PD: robosuite's controller costs ~20x more
                q, dq = robot._ref_joint_pos_indexes, robot._ref_joint_vel_indexes
                d.ctrl[robot._ref_arm_joint_actuator_indexes] = (
                    d.qfrc_bias[dq] + HOLD_KP * (self._held[arm] - d.qpos[q]) - HOLD_KD * d.qvel[dq]
                )
            else:
                robot.control(action[cutoff : cutoff + robot.action_dim], policy_step=policy_step)
            cutoff += robot.action_dim
        d.xfrc_applied[:] = 0
        for body_id, wrench in self._pushes.values():
            self.mj_data.xfrc_applied[body_id] += wrench(self.mj_model, self.mj_data)

    def reward(self, action=None) -> float:
        return 0.0

    # --- the world's own interface ---------------------------------------------------------
    def start(self, seed: int) -> np.random.Generator:
        """A seeded reset: robosuite's reset, then the suite's placement from `seed`."""
        super().reset()
        rng = np.random.default_rng(seed)
        self.wrench_offset[:] = 0
        self.joint_offset[:] = 0
        self._wrench_bias[:] = 0
        self._place_objects(rng)
        for t in self.tactile.values():
            t.reset()
        return rng

    def act(self, joints: np.ndarray, grippers: np.ndarray) -> None:
        """One control step: 12 absolute arm joint targets (left then right), 2 gripper commands."""
        joints, grippers = np.asarray(joints, dtype=np.float64), np.asarray(grippers, dtype=np.float64)
        action = np.concatenate([joints[:6], grippers[:1], joints[6:], grippers[1:]])
        super().step(action)
        self._tactile = np.concatenate([self.tactile[a].read(self.mj_model, self.mj_data) for a in ARMS])

    def set_arm_joints(self, arm: str, q: np.ndarray) -> None:
        """Teleport an arm (reset-time only) and aim its controller at the same joints."""
        robot = self.arm[arm]
        self.mj_data.qpos[robot._ref_joint_pos_indexes] = q
        self.mj_data.qvel[robot._ref_joint_vel_indexes] = 0
        mujoco.mj_forward(self.mj_model, self.mj_data)

    def hold_arm(self, arm: str, q: np.ndarray) -> None:
        """Park `arm` at joints `q` until the next reset: its controller stops and its share of
        `act`'s targets is ignored (for an arm that only has to stay out of the way)."""
        self.set_arm_joints(arm, q)
        self._held[arm] = np.asarray(q, dtype=np.float64).copy()

    def push(self, name: str, body_id: int, wrench: Wrench | None) -> None:
        """Apply (or, with None, remove) an external wrench on a body at every physics step."""
        if wrench is None:
            self._pushes.pop(name, None)
        else:
            self._pushes[name] = (body_id, wrench)

    def base_xy(self, arm: str) -> np.ndarray:
        """Where an arm stands, in the table plane."""
        body = self.arm[arm].robot_model.root_body
        return self.mj_data.xpos[mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, body)][:2].copy()

    def set_lighting(self, rng: np.random.Generator | None) -> None:
        """Random light colour, direction and intensity (None: the default light)."""
        m = self.mj_model
        m.light_diffuse[:], m.light_ambient[:] = DEFAULT_LIGHT["diffuse"], DEFAULT_LIGHT["ambient"]
        m.light_dir[:] = self.compiled_light_dir
        if rng is None:
            return
        for light in range(m.nlight):
            colour = rng.uniform(0.4, 1.0, 3) * rng.uniform(0.5, 1.1)
            m.light_diffuse[light] = np.clip(colour, 0, 1)
            m.light_ambient[light] = np.clip(rng.uniform(0.0, 0.3, 3), 0, 1)
            direction = np.array([rng.uniform(-0.6, 0.6), rng.uniform(-0.6, 0.6), -1.0])
            m.light_dir[light] = direction / np.linalg.norm(direction)

    def pads_touch(self, arm: str, bodies: int | list[int]) -> bool:
        """Both finger pads of `arm` touch `bodies` (a body id, or several that count as one
        object): a grasp, not a brush."""
        m, d = self.mj_model, self.mj_data
        bodies, touching = np.atleast_1d(bodies), set()
        for c in d.contact[: d.ncon]:
            for pad, other in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
                if pad in self.pad_geoms[arm] and m.geom_bodyid[other] in bodies:
                    touching.add(pad)
        return len(touching) == 2

    def arm_joints(self, arm: str) -> np.ndarray:
        return self.mj_data.qpos[self.arm[arm]._ref_joint_pos_indexes].copy()

    def tcp_pose(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        sid = self.site_id[arm]
        return self.mj_data.site_xpos[sid].copy(), self.mj_data.site_xmat[sid].reshape(3, 3).copy()

    def gripper_opening(self, arm: str) -> float:
        """Distance between the two finger pads' contact faces (metres)."""
        a, b = self.pad_geoms[arm]
        centre_gap = np.linalg.norm(self.mj_data.geom_xpos[a] - self.mj_data.geom_xpos[b])
        return float(centre_gap - self.mj_model.geom_size[a].min() - self.mj_model.geom_size[b].min())

    def raw_wrench(self) -> np.ndarray:
        """Both F/T sensors in their own frames: fx fy fz tx ty tz, left then right."""
        parts = []
        for robot in self.robots:
            parts += [robot.ee_force["right"], robot.ee_torque["right"]]
        return np.concatenate(parts)

    def wrench(self) -> np.ndarray:
        """The F/T readings as recorded: tared (see `zero_wrench`), plus any test offset."""
        return self.raw_wrench() - self._wrench_bias + self.wrench_offset

    def wrench_world(self) -> np.ndarray:
        """The zeroed readings rotated into the world frame (forces, then torques, per arm)."""
        wrench = self.wrench()
        parts = []
        for i, a in enumerate(ARMS):
            mat = self.mj_data.site_xmat[self.ft_site[a]].reshape(3, 3)
            parts += [mat @ wrench[6 * i : 6 * i + 3], mat @ wrench[6 * i + 3 : 6 * i + 6]]
        return np.concatenate(parts)

    def zero_wrench(self) -> None:
        """Tare the F/T sensors on what they carry now (gripper and held load)."""
        self._wrench_bias = self.raw_wrench()

    def observe(self) -> dict[str, np.ndarray]:
        """The world's readings, in the units and layout of the schema's features."""
        joints = np.concatenate([self.arm_joints(a) for a in ARMS])
        openings = np.array([self.gripper_opening(a) for a in ARMS])
        tcp = []
        for a in ARMS:
            pos, mat = self.tcp_pose(a)
            quat = quat_wxyz(mat)
            # q and -q are one rotation; keep the hemisphere of the tool-down pose so that a
            # tool pointing down (w near 0) does not flip sign from frame to frame
            tcp += [pos, quat if quat @ TOOL_DOWN_QUAT[a] >= 0 else -quat]
        return {
            "joints": np.concatenate([joints, openings]) + self.joint_offset,
            "tcp": np.concatenate(tcp),
            "wrench": self.wrench(),
            "tactile": getattr(self, "_tactile", np.zeros(2 * GripperTactile.size)),
        }

    def render(self, camera: str) -> np.ndarray:
        """One RGB frame of a configured camera (uint8 HxWx3)."""
        height, width = self.camera_sizes[camera]
        renderer = self._renderers.get((height, width))
        if renderer is None:
            self.mj_model.vis.quality.offsamples = 0  # multisampling doubles the cost of a small frame
            renderer = mujoco.Renderer(self.mj_model, height, width)
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = self.reflections
            renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
            self._renderers[(height, width)] = renderer
        renderer.update_scene(self.mj_data, camera=self.camera_ids[camera], scene_option=self._scene_option)
        return renderer.render().copy()

    def images(self) -> dict[str, np.ndarray]:
        return {name: self.render(name) for name in self.camera_sizes}

    def close(self) -> None:
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        super().close()
