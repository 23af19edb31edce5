"""The slip environment (a trial in the slip world), demonstrations, and the loosening grid search."""

from __future__ import annotations

from typing import Any

import numpy as np
from mmhub.envs.common.features import TACTILE

from mmhub.language import describe, instruction_rng
from mmhub.suite import Episode, StepResult, SuiteEnv

from .objects import TRAINING_OBJECTS, SlipObject, get_object, loosening
from .suite import (
    CALIBRATION_ANGLE,
    CALIBRATION_SECONDS,
    DEMO_END_DEG,
    DYNAMIC_ACCEL,
    DYNAMIC_SECONDS,
    FPS,
    GRASP_CAMERA_SIZE,
    GRASP_IMAGE,
    HANGING_DEG,
    HANGING_REST_STEPS,
    MAX_LOOSENING,
    MAX_SECONDS,
    REST_RATE,
    REST_STEPS,
    SCHEMA,
    SLOPE_DEG,
    SLOPE_STEPS,
    TEMPLATES,
    TOLERANCE,
)
from .world import FORWARD_TOOL, SlipWorld, rot_x


class SlipEnv(SuiteEnv):
    """A slip trial. The action is the gripper command in units; the env loosens the grip by the
    object's calibrated amount at reset (`observation["grip.loosened"]` is that command) and gives the
    slope itself, so a controller only chooses when to send 255 (close). With `grasp_camera` every
    observation carries the grasp view too (what a `grasp_camera` collection records)."""

    def __init__(
        self,
        object: int = TRAINING_OBJECTS[1],  # noqa: A002 - the suite's own word
        dynamic: bool = False,
        target: float = 90.0,
        loosening_units: int | None = None,
        grasp_camera: bool = False,
    ) -> None:
        self.obj = get_object(object)
        self.dynamic = dynamic
        self.target = target
        self.loosening = loosening(self.obj) if loosening_units is None else loosening_units
        self.world = SlipWorld(self.obj, cameras={"grasp": GRASP_CAMERA_SIZE} if grasp_camera else None)

    @property
    def loosened_command(self) -> float:
        return 255.0 - self.loosening

    def reset(self, seed: int) -> dict[str, Any]:
        self.rng = self.world.start(seed)
        self.task = instruction(self.obj, self.target, instruction_rng(seed))
        self.steps, self.closed_at, self._rest = 0, None, 0
        self.joints = self.world.hold_joints.copy()
        self.world.command = self.loosened_command
        return self.observation()

    def observation(self) -> dict[str, Any]:
        readings = self.world.observe()
        obs = {
            "observation.state": readings["joints"],
            "observation.joints": readings["joints"],
            "observation.tactile": readings["tactile"][: len(TACTILE)],
            "observation.wrench": readings["wrench"][:6],  # the holding (left) arm
            "annotation.object_angle": np.array([self.world.angle]),
            "annotation.grip_force": np.array([self.world.grip_force]),
        }
        obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        if "grasp" in self.world.camera_sizes:
            obs["observation.images.grasp"] = self.world.render("grasp")
        obs["grip.loosened"] = np.float32(self.loosened_command)
        obs["goal.angle"] = np.float32(self.target)
        obs["task"] = self.task
        return obs

    def _tool_target(self) -> np.ndarray:
        pos, mat = self.world.hold_pose
        tilt = np.radians(SLOPE_DEG) * min(1.0, self.steps / SLOPE_STEPS)
        if self.dynamic:
            pos = pos - dynamic_displacement(self.steps / FPS - SLOPE_STEPS / FPS) * FORWARD_TOOL[:, 2]
        return self.world.ik["left"].solve(self.joints, pos, mat @ rot_x(tilt))

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (1,) or not np.isfinite(action).all():
            raise ValueError(f"slip action must be one finite gripper command, got shape {action.shape}")
        command = float(np.clip(action[0], 0.0, 255.0))
        if command >= 255.0 and self.closed_at is None:
            self.closed_at = self.steps
        before = self.world.angle
        self.world.command = command
        self.joints = self._tool_target()
        self.world.act_arm(self.joints)
        self.steps += 1
        resting = abs(self.world.angle - before) < REST_RATE
        self._rest = self._rest + 1 if resting and self.closed_at is not None else 0
        held = self.world.held()
        done = bool(
            not held
            or self._rest >= REST_STEPS
            or self.steps >= MAX_SECONDS * FPS
            or self.world.angle > DEMO_END_DEG + 20
        )
        info = {
            "angle": self.world.angle,
            "angle_in_gripper": self.world.angle_in_gripper(),
            "held": held,
            "closed_at": self.closed_at,
            "object": self.obj.index,
            "target": self.target,
        }
        return StepResult(self.observation(), float(done and self.success()), done, info)

    def success(self) -> bool:
        return (
            self.closed_at is not None
            and self.world.held()
            and abs(self.world.angle - self.target) <= TOLERANCE
        )

    def close(self) -> None:
        self.world.close()


def instruction(obj: SlipObject, target: float, rng: np.random.Generator) -> str:
    return describe(TEMPLATES, rng).replace("<object>", obj.name).replace("<angle>", f"{target:.0f}")


def dynamic_displacement(t: float) -> float:
    """How far the gripper has moved back (m) `t` seconds after the slope: accelerate, then brake."""
    a, T = DYNAMIC_ACCEL, DYNAMIC_SECONDS
    t = min(max(t, 0.0), 2 * T)
    return 0.5 * a * t**2 if t <= T else a * T**2 - 0.5 * a * (2 * T - t) ** 2


def run_slip(env: SlipEnv, seed: int, until_deg: float, seconds: float) -> tuple[list, list, float | None]:
    """Hold the loosened grip until the object passes `until_deg`, or comes to rest hanging (past
    `HANGING_DEG`: friction can stop it short of 180), or `seconds` pass, or it falls. Returns the
    (observations, actions) and when it got there, None if it did not."""
    obs = env.reset(seed)
    observations, actions = [], []
    action = np.array([env.loosened_command], dtype=np.float32)
    resting = 0
    for step in range(int(seconds * FPS)):
        observations.append(obs)
        actions.append(action)
        before = env.world.angle
        obs = env.step(action).observation
        resting = resting + 1 if abs(env.world.angle - before) < REST_RATE else 0
        if env.world.angle > until_deg or (env.world.angle > HANGING_DEG and resting >= HANGING_REST_STEPS):
            return observations, actions, (step + 1) / FPS
        if not env.world.held():
            break
    return observations, actions, None


def calibrate_loosening(obj: SlipObject, seed: int = 0) -> tuple[int | None, list[dict[str, float]]]:
    """The research's grid search: open 0..15 units after a full grasp and take the smallest opening
    at which the object slips past 90 degrees within 7 s. Returns it (None if no opening does) and
    every trial's outcome."""
    env = SlipEnv(object=obj.index, loosening_units=0)
    trials = []
    try:
        for units in range(MAX_LOOSENING + 1):
            env.loosening = units
            _, _, passed = run_slip(env, seed, CALIBRATION_ANGLE, CALIBRATION_SECONDS)
            trials.append({"units": units, "seconds_to_90": passed, "final_angle": env.world.angle})
            if passed is not None:
                return units, trials
    finally:
        env.close()
    return None, trials


def record_demonstration(
    seed: int,
    object: int,  # noqa: A002
    dynamic: bool,
    grasp_camera: bool = False,
) -> Episode:
    """The loosened grip held until the object hangs down, from `seed`, as a recorded episode."""
    env = SlipEnv(object=object, dynamic=dynamic, target=DEMO_END_DEG, grasp_camera=grasp_camera)
    try:
        observations, actions, seconds = run_slip(env, seed, DEMO_END_DEG, MAX_SECONDS)
        held = env.world.held()
    finally:
        env.close()
    schema_keys = {*SCHEMA.names, GRASP_IMAGE.name, "task"}
    frames = [
        {**{k: v for k, v in o.items() if k in schema_keys}, "action": a}
        for o, a in zip(observations, actions, strict=True)
    ]
    metadata = {
        "seed": seed,
        "object": env.obj.index,
        "object_name": env.obj.name,
        "mass_g": env.obj.mass_g,
        "radius_cm": env.obj.radius_cm,
        "deformable": env.obj.deformable,
        "loosening_units": env.loosening,
        "dynamic": env.dynamic,
        "expert_success": bool(seconds is not None and held),
        "slip_seconds": seconds,
    }
    return Episode(frames, metadata)
