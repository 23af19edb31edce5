"""The slip world: the left UR5e holds an object between its finger pads, grip axis horizontal.

Physics of the grip, as modelled here:
- The gripper is a parallel-jaw gripper (robosuite's Panda hand on the UR5e; the Robotiq 85's
  passive finger joints let the pads tilt under a light grip, so rotational slip was not clean).
  Its stroke is widened to 10 cm so the 4.6 cm-radius object fits.
- The object touches the pads only with two short ridges, 2 x its radius apart across the grip: a
  line contact (two MuJoCo contact points per pad) whose image on the 4x7 taxels turns with the
  object, which is what lets the tactile array see the angle. Its centre of mass sits `COM_HEIGHT` above
  the grip, so gravity turns it about the grip axis once the grip torque is too small.
- Gripper commands are Robotiq-style position units (0-255, 255 = full grasp, 0.33 mm of opening
  per unit). Opening k units after a full grasp relieves the compressed fingertip skin: the squeeze
  per pad is `FULL_GRIP * (1 - k * UNIT / skin)^1.5` (Hertzian), with `skin` the compression at full
  grasp (larger for deformable objects). Force changes reach the pads with a first-order lag
  (`GRIP_LAG`), like a real gripper's motor.
- The skin also resists slipping with a viscous torque proportional to the squeeze (rubber's
  velocity-dependent friction), which makes slips take seconds as in the research, not tenths.
- Friction is made nearly exact (impratio 200), so a held object does not creep.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import mujoco
import numpy as np
from robosuite.models.objects import CompositeObject

from ..common.world import TOOL_DOWN, DualArmWorld
from .objects import SlipObject

GRASP_TCP = np.array([0.1, 0.0, 1.0])  # where the object is taken, then lifted by LIFT
LIFT = 0.1
PAD_BEHIND_TCP = 0.0036  # the Panda pads' centres sit this far behind its grip site
COM_HEIGHT = 0.08  # centre of mass above the grip point, along the object
LENGTH, BELOW_GRIP = 0.18, 0.03  # object length; how much of it is below the grip
# half length of the line contact on each pad; a soft object flattens into a longer one. At 2.5 mm
# the 519 g soft box crept on under a full grasp (0.40 N m of friction torque against 0.41 of
# gravity at 90 degrees): 25 degrees past any target in 10 s. At 4 mm the foam bar no longer
# slipped at the grid's widest opening (15 units)
COLLAR_HALF = {False: 0.0025, True: 0.0032}
RIDGE_RADIUS = 0.004
UNIT = 0.085 / 255  # opening per gripper unit (m): the Robotiq 2F-85's scale
SKIN = {False: 15 * UNIT / 2, True: 17 * UNIT / 2}  # skin + object compression per pad at full grasp
# the fingertip skin's compliance, for every object. At 0.01 s a rigid object's ridge rode up on
# one end past about 90 degrees: one contact point per pad, and the tactile image lost the angle
CONTACT_SOLREF = (0.02, 1.0)
FULL_GRIP = 80.0  # N per pad at a full grasp
GRIP_LAG = 0.05  # s, time constant of the squeeze following a command
SKIN_DAMPING = 0.002  # N m s / rad of slip, per newton of squeeze (+-30% per episode)
PAD_FRICTION = 1.0  # rubber fingertip skin
FINGER_STROKE = 0.05  # m per finger (robosuite's Panda hand: 0.04)
IMPRATIO = 200.0
FINGER_KP = 20000.0  # N/m (robosuite's Panda hand: 1000)
OPEN_FORCE = 20.0  # N, finger force limit while moving open
DROPPED = 0.03  # m between grip point and pads: the object has fallen out


def rot_x(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


# tool pointing along +y (away from the left arm), fingers closing along x, tool y up
FORWARD_TOOL = rot_x(np.pi / 2) @ TOOL_DOWN["left"]


def squeeze(command: float, deformable: bool) -> float:
    """Per-pad grip force (N) for a gripper command in units (255 = full grasp)."""
    compression = SKIN[deformable] - max(0.0, 255.0 - command) * UNIT / 2  # each pad gets half
    return FULL_GRIP * max(0.0, compression / SKIN[deformable]) ** 1.5


class SlipWorld(DualArmWorld):
    """One object in the left gripper; `angle` is its rotation about the grip axis (degrees)."""

    # looking along the grip axis from beside the held object, so its turn shows in profile
    extra_cameras = {"grasp": ((0.5, 0.0, 1.15), (0.1, 0.0, 1.13))}

    def __init__(self, obj: SlipObject, **world_options) -> None:
        self.obj = obj
        self.command = 255.0
        self._force = FULL_GRIP
        self._fixture: np.ndarray | None = None
        super().__init__(control_freq=100, gripper="PandaGripper", **world_options)

    # --- scene -------------------------------------------------------------------------------
    def _scene_objects(self) -> list:
        r, soft = self.obj.radius, self.obj.deformable
        ridge = r - RIDGE_RADIUS  # the two ridges the pads touch, 2r apart across the grip
        self.object_model = CompositeObject(
            "slip_object",
            total_size=[r, r, LENGTH / 2],
            geom_types=["capsule", "capsule", "cylinder"],
            geom_sizes=[[RIDGE_RADIUS, COLLAR_HALF[soft]]] * 2 + [[0.8 * r, LENGTH / 2]],
            geom_locations=[[ridge, 0, 0], [-ridge, 0, 0], [0, 0, LENGTH / 2 - BELOW_GRIP]],
            geom_names=["ridge_a", "ridge_b", "body"],
            geom_rgbas=[self.obj.rgba] * 3,
            geom_frictions=[[1.0, 0.005, 0.0001]] * 3,
            locations_relative_to_center=True,
            solref=CONTACT_SOLREF,
            obj_types=["collision"] * 3,
        )
        # the mass and its distribution are the object's, not the geoms' density
        i_across = self.obj.mass * (3 * r**2 + LENGTH**2) / 12
        inertial = ET.Element(
            "inertial",
            pos=f"0 0 {COM_HEIGHT}",
            mass=str(self.obj.mass),
            diaginertia=f"{i_across} {i_across} {self.obj.mass * r**2 / 2}",
        )
        self.object_model.get_obj().insert(0, inertial)
        return [self.object_model]

    def _setup_references(self) -> None:
        super()._setup_references()
        m = self.mj_model
        self.object_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, self.object_model.root_body)
        joint = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, self.object_model.joints[0])
        self.object_qpos, self.object_qvel = m.jnt_qposadr[joint], m.jnt_dofadr[joint]
        body_geom = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, self.object_model.naming_prefix + "body")
        m.geom_contype[body_geom] = m.geom_conaffinity[body_geom] = 0  # only the ridges touch
        m.geom_rgba[m.geom_bodyid == self.object_body] = self.obj.rgba  # robosuite paints collision geoms red
        self.finger_actuators = np.array(self.arm["left"]._ref_joint_gripper_actuator_indexes["right"])
        for actuator, sign in zip(self.finger_actuators, (1, -1), strict=True):
            m.jnt_range[m.actuator_trnid[actuator, 0]] = sorted((0.0, sign * FINGER_STROKE))
            m.actuator_ctrlrange[actuator] = sorted((0.0, sign * FINGER_STROKE))
        m.actuator_forcelimited[self.finger_actuators] = 1
        # a stiff position loop, so the squeeze is set by the force limit alone, at any width
        m.actuator_gainprm[self.finger_actuators, 0] = FINGER_KP
        m.actuator_biasprm[self.finger_actuators, 1] = -FINGER_KP
        for geom in self.pad_geoms["left"]:
            m.geom_friction[geom] = (PAD_FRICTION, 0.005, 0.0001)
        m.opt.impratio = IMPRATIO  # near-exact (Coulomb) friction: a held object does not creep
        self.pad_body = m.geom_bodyid[self.pad_geoms["left"][0]]

    def _pre_action(self, action, policy_step=False) -> None:
        super()._pre_action(action, policy_step)
        m, d = self.mj_model, self.mj_data
        target = squeeze(self.command, self.obj.deformable)
        self._force += (target - self._force) * min(1.0, m.opt.timestep / GRIP_LAG)
        closing = target > 0 or self._force > 0.05
        d.ctrl[self.finger_actuators] = (0.0, 0.0) if closing else (FINGER_STROKE, -FINGER_STROKE)
        limit = self._force if closing else OPEN_FORCE
        m.actuator_forcerange[self.finger_actuators] = (-limit, limit)
        if self._fixture is not None:  # the object sits in a fixture while the fingers close on it
            d.qpos[self.object_qpos : self.object_qpos + 7] = self._fixture
            d.qvel[self.object_qvel : self.object_qvel + 6] = 0
        elif self.held():
            axis = self.tcp_pose("left")[1][:, 0]
            torque = self.skin_damping * 2 * self._force * self._slip_rate()  # both pads resist
            d.xfrc_applied[self.object_body, 3:] -= torque * axis

    def _slip_rate(self) -> float:
        """Angular velocity of the object relative to the fingers about the grip axis (rad/s)."""
        obj, pad = np.empty(6), np.empty(6)
        mujoco.mj_objectVelocity(
            self.mj_model, self.mj_data, mujoco.mjtObj.mjOBJ_BODY, self.object_body, obj, 0
        )
        mujoco.mj_objectVelocity(self.mj_model, self.mj_data, mujoco.mjtObj.mjOBJ_BODY, self.pad_body, pad, 0)
        return float((obj[:3] - pad[:3]) @ self.tcp_pose("left")[1][:, 0])

    # --- reset: grasp in a fixture, full grasp, lift ------------------------------------------
    def _place_objects(self, rng: np.random.Generator) -> None:
        q = self.ik["left"].solve(self.arm["left"].init_qpos, GRASP_TCP, TOOL_DOWN["left"], iterations=300)
        for a in np.linspace(0, np.pi / 2, 10):  # turn the tool to horizontal through a continuous path
            q = self.ik["left"].solve(
                q, GRASP_TCP, rot_x(a) @ TOOL_DOWN["left"], iterations=100, tolerance=1e-9
            )
        self.set_arm_joints("left", q)
        for actuator, sign in zip(self.finger_actuators, (1, -1), strict=True):  # fingers wide open
            self.mj_data.qpos[self.mj_model.jnt_qposadr[self.mj_model.actuator_trnid[actuator, 0]]] = (
                sign * FINGER_STROKE
            )
        mujoco.mj_forward(self.mj_model, self.mj_data)
        self.right_joints = self.arm_joints("right")
        # where the demonstrator put the object: a little off centre and off upright, per episode
        grip = (
            GRASP_TCP
            - PAD_BEHIND_TCP * FORWARD_TOOL[:, 2]
            + rng.uniform(-0.0015, 0.0015) * FORWARD_TOOL[:, 1]
        )
        tilt = np.radians(rng.uniform(-2.0, 2.0))
        self.skin_damping = SKIN_DAMPING * rng.uniform(0.7, 1.3)  # the skin's condition varies by demo
        quat = np.array([np.cos(tilt / 2), np.sin(tilt / 2), 0.0, 0.0])  # about world x = the grip axis
        self._fixture = np.concatenate([grip, quat])
        self.command, self._force, self._angle = 0.0, 0.0, 0.0
        for _ in range(10):
            self.act_arm(q)
        self.command = 255.0  # full grasp
        for _ in range(30):
            self.act_arm(q)
        self._fixture = None
        tool = self.tcp_pose("left")[1]
        for i in range(1, 41):  # lift
            q = self.ik["left"].solve(q, GRASP_TCP + (0, 0, LIFT * i / 40), tool)
            self.act_arm(q)
        for _ in range(10):
            self.act_arm(q)
        self.hold_joints, self.hold_pose = q, self.tcp_pose("left")
        self.zero_wrench()  # tared on the hand and the object it holds, as after a real lift
        self._angle = self._raw_angle()
        for t in self.tactile.values():
            t.reset()

    def act_arm(self, left_joints: np.ndarray) -> None:
        """One control step: the left arm to `left_joints`, the right arm parked, the grip as commanded."""
        self.act(np.concatenate([left_joints, self.right_joints]), np.full(2, -1.0))
        self._angle += (self._raw_angle() - self._angle + 180.0) % 360.0 - 180.0  # unwrap

    # --- readings ------------------------------------------------------------------------------
    def _raw_angle(self) -> float:
        axis = self.mj_data.xmat[self.object_body].reshape(3, 3)[:, 2]
        return float(np.degrees(np.arctan2(axis @ FORWARD_TOOL[:, 2], axis[2])))  # from up toward forward

    @property
    def angle(self) -> float:
        """Object angle about the grip axis (deg), measured in the gripper's frame as it grasped the
        object (upright): 0 upright, 180 hanging down, growing as it tips away from the arm. Like the
        research's accelerometer it is referenced to gravity, so after the 10-degree slope a held
        object reads about 10 degrees."""
        return self._angle

    def angle_in_gripper(self) -> float:
        """The same angle relative to the gripper's current orientation (deg)."""
        tool = self.tcp_pose("left")[1]
        gripper_tilt = np.degrees(np.arctan2(tool[:, 1] @ FORWARD_TOOL[:, 2], tool[2, 1]))
        return self._angle - float(gripper_tilt)

    def grip_offset(self) -> float:
        """Distance from the object's grip point to the middle of the pads (m)."""
        pads = np.mean([self.mj_data.geom_xpos[g] for g in self.pad_geoms["left"]], axis=0)
        return float(np.linalg.norm(self.mj_data.xpos[self.object_body] - pads))

    def held(self) -> bool:
        return self.grip_offset() < DROPPED

    @property
    def grip_force(self) -> float:
        """The squeeze per pad the gripper applies now (N)."""
        return self._force
