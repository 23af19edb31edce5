"""`slip`: the left arm holds an object in a loosened grip and lets it turn under gravity (100 Hz).

The research's protocol: grasp with full force, lift, open the gripper by the object's calibrated
number of units, give the gripper a 10-degree slope; the object then pivots about the grip axis.
A demonstration lets it slip until it passes 180 degrees; a controlled trial closes the gripper
when the policy says so, and succeeds if the object comes to rest within `TOLERANCE` of the target.
In the dynamic variant the gripper, after the slope, jerks back toward the arm (8 m/s^2 for
0.15 s, then brakes): the inertial torque on the object, not gravity alone, starts the slip (the
research's "rotate the object using acceleration"), which then runs on under gravity.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mmhub.language import describe
from mmhub.registry import SUITES
from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, StepResult, Suite, SuiteEnv, flag_option

from .features import TACTILE, joint_features, tactile_feature
from .slip_objects import OBJECTS, TRAINING_OBJECTS, SlipObject, get_object, loosening
from .slip_world import FORWARD_TOOL, SlipWorld, rot_x

FPS = 100
SLOPE_DEG, SLOPE_STEPS = 10.0, 20  # the initial slope, given over 0.2 s
DYNAMIC_ACCEL, DYNAMIC_SECONDS = 8.0, 0.15  # m/s^2 back toward the arm, then as long braking
DEMO_END_DEG = 178.0  # a demonstration ends once the object hangs down (gravity only brings it to 180)
MAX_SECONDS = 10.0
CALIBRATION_SECONDS, CALIBRATION_ANGLE = 7.0, 90.0  # the grid search's criterion
MAX_LOOSENING = 15  # units the grid search tries after a full grasp
TOLERANCE = 8.0  # degrees: a trial stopped this close to its target is a success
REST_STEPS, REST_RATE = 10, 0.05  # at rest: under 0.05 deg per step for 10 steps
HANGING_DEG, HANGING_REST_STEPS = 150.0, 30  # come to rest past 150 degrees: it has slipped through
TEMPLATES = [
    "let the <object> slip to <angle> degrees",
    "{rotate|turn|tip} the <object> to <angle> degrees in the gripper",
    "{use slip to|let gravity} {rotate|turn} the <object> {to|until} <angle> degrees",
]

SCHEMA = SuiteSchema(
    suite="slip",
    fps=FPS,
    robot_type="dual_ur5e",
    description="one UR5e lets an object slip in a loosened grip and stops it at a target angle (100 Hz)",
    features=(
        *joint_features(),
        tactile_feature(),
        Feature(
            "action",
            "float32",
            (1,),
            ("left_gripper_units",),
            "left gripper command, Robotiq-style units (255 = full grasp, 0.33 mm of opening per unit)",
        ),
        Feature(
            "annotation.object_angle",
            "float32",
            (1,),
            ("angle_deg",),
            "object angle relative to the gripper from the simulator (deg, 0 upright, growing as it slips)",
        ),
        Feature("annotation.grip_force", "float32", (1,), ("newton",), "squeeze per finger pad (N)"),
    ),
    episode_metadata={
        "seed": "the episode's seed",
        "object": "object number 1..8 (1 and 2 are the training objects)",
        "object_name": "a short name for the object",
        "mass_g": "object mass (g)",
        "radius_cm": "radius of the grasped section (cm)",
        "deformable": "soft object (softer, longer contact)",
        "loosening_units": "gripper units opened after the full grasp (from the grid search)",
        "dynamic": "whether the gripper jerked back to induce the slip",
        "expert_success": "it slipped until it hung down (past 178 deg, or at rest past 150) and stayed held",
        "slip_seconds": "time from loosening until it hung down",
    },
)


class SlipEnv(SuiteEnv):
    """A slip trial. The action is the gripper command in units; the env loosens the grip by the
    object's calibrated amount at reset (`observation["grip.loosened"]` is that command) and gives the
    slope itself, so a controller only chooses when to send 255 (close)."""

    def __init__(
        self,
        render: bool = False,
        object: int | str = TRAINING_OBJECTS[1],  # noqa: A002 - the suite's own word
        dynamic: bool | str = False,
        target: float | str = 90.0,
        loosening_units: int | str | None = None,
    ) -> None:
        self.obj = get_object(object)
        self.dynamic = flag_option(dynamic, "dynamic")
        self.target = float(target)
        if not 0 < self.target < 180:
            raise ValueError(f"slip target must be between 0 and 180 degrees, got {self.target}")
        self.loosening = loosening(self.obj) if loosening_units is None else int(loosening_units)
        self.world = SlipWorld(self.obj)

    @property
    def loosened_command(self) -> float:
        return 255.0 - self.loosening

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        self.rng = self.world.start(seed)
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
            "annotation.object_angle": np.array([self.world.angle]),
            "annotation.grip_force": np.array([self.world.grip_force]),
        }
        obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        obs["grip.loosened"] = np.float32(self.loosened_command)
        obs["goal.angle"] = np.float32(self.target)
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


@SUITES.register("slip")
class SlipSuite(Suite):
    name = "slip"
    schema = SCHEMA
    max_steps = int(MAX_SECONDS * FPS)
    options = ("object", "dynamic", "target", "loosening_units")

    def make_env(self, render: bool = False, **options: Any) -> SlipEnv:
        unknown = set(options) - set(self.options)
        if unknown:
            raise ValueError(f"slip environments take {list(self.options)}, got {sorted(unknown)}")
        return SlipEnv(render=render, **options)

    def rollout_conditions(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """Every object, unless one is named: the research's generalisation protocol."""
        if "object" in options:
            return [dict(options)]
        return [{**options, "object": obj.index} for obj in OBJECTS]

    def record_episode(self, seed: int, **options: Any) -> Episode:
        unknown = set(options) - {"object", "dynamic"}
        if unknown:
            raise ValueError(f"slip demonstrations take options object and dynamic, got {sorted(unknown)}")
        env = SlipEnv(**options)
        try:
            observations, actions, seconds = run_slip(env, seed, DEMO_END_DEG, MAX_SECONDS)
            held = env.world.held()
        finally:
            env.close()
        rng = np.random.default_rng(seed)
        task = (
            describe(TEMPLATES, rng)
            .replace("<object>", env.obj.name)
            .replace("<angle>", f"{DEMO_END_DEG:.0f}")
        )
        schema_keys = set(SCHEMA.names)
        frames = [
            {**{k: v for k, v in o.items() if k in schema_keys}, "action": a, "task": task}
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

    def report_rollouts(self, report, results: list, out) -> None:
        """Final-angle offset from the target per object (the research's Figure 2.9)."""
        import matplotlib.pyplot as plt

        from mmhub.reports import Table

        by_object: dict[int, list] = {}
        for r in results:
            by_object.setdefault(int(r.info["object"]), []).append(r)
        rows, offsets = [], {}
        for index in sorted(by_object):
            runs = by_object[index]
            offsets[index] = np.array([r.info["angle"] - r.info["target"] for r in runs])
            obj = get_object(index)
            o = offsets[index]
            rows.append(
                [
                    index,
                    obj.name + (" (training)" if index in TRAINING_OBJECTS else ""),
                    len(runs),
                    float(o.mean()),
                    float(o.std()),
                    float(np.abs(o).mean()),
                    f"{sum(r.success for r in runs)}/{len(runs)}",
                    "yes" if abs(o.mean()) <= TOLERANCE else "no",
                ]
            )
        report.metrics["per_object"] = {
            str(row[0]): {"mean_offset_deg": row[3], "std_deg": row[4], "mean_abs_offset_deg": row[5]}
            for row in rows
        }
        report.tables.append(
            Table(
                f"Final angle minus target per object ({TOLERANCE:.0f}-degree tolerance)",
                [
                    "object",
                    "name",
                    "trials",
                    "mean offset",
                    "std",
                    "mean |offset|",
                    "within tolerance",
                    "mean ok",
                ],
                rows,
            )
        )
        figure, axis = plt.subplots(figsize=(8, 4))
        indices = sorted(offsets)
        axis.boxplot([offsets[i] for i in indices], showfliers=True)
        for x, i in enumerate(indices, start=1):
            axis.scatter(np.full(len(offsets[i]), x), offsets[i], s=10, color="tab:gray", zorder=3)
            axis.text(
                x, axis.get_ylim()[1], f"{offsets[i].mean():+.1f}", color="tab:blue", ha="center", va="top"
            )
        axis.set_xticks(range(1, len(indices) + 1), [str(i) for i in indices])
        axis.axhspan(-TOLERANCE, TOLERANCE, color="tab:green", alpha=0.1)
        axis.axhline(0, color="grey", lw=0.8)
        axis.set_xlabel("object (1, 2: training)")
        axis.set_ylabel("final angle - target (deg)")
        report.add_figure(out, "offset_per_object.png", "Final-angle offset per object (blue: mean)", figure)
