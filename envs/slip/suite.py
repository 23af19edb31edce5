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

import dataclasses
from dataclasses import dataclass
from typing import Any

import numpy as np
from mmhub.envs.common.features import WRENCH, joint_features, tactile_feature

from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, Suite, SuiteOptions, option

from .objects import BENCHMARK_OBJECTS, EXTRA_TRAINING_OBJECTS, OBJECTS, TRAINING_OBJECTS, get_object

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
GRASP_CAMERA_SIZE = (64, 64)  # the grasp_camera view: what the object does is all it needs to show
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
            "observation.wrench",
            "float32",
            (6,),
            WRENCH[:6],
            "the holding (left) wrist's F/T sensor in its own frame (N, N m), zeroed once the object "
            "is lifted: the object's turning shifts its weight's moment about the wrist",
        ),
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
        "object": "object number 1..10 (1 and 2 the research's training objects, 3-8 unseen, 9 and 10 "
        "extra training objects)",
        "object_name": "a short name for the object",
        "mass_g": "object mass (g)",
        "radius_cm": "radius of the grasped section (cm)",
        "deformable": "soft object (softer, longer contact)",
        "loosening_units": "gripper units opened after the full grasp (from the grid search)",
        "dynamic": "whether the gripper jerked back to induce the slip",
        "expert_success": "it slipped until it hung down (past 178 deg, or at rest past 150) and stayed held",
        "slip_seconds": "time from loosening until it hung down",
    },
    runtime_keys={
        "task": "the instruction: which object, and the angle to stop it at",
        "grip.loosened": "the loosened gripper command (units) the env set at reset",
        "goal.angle": "the target angle (deg) a controlled trial must stop the object at",
    },
)


@dataclass(frozen=True)
class SlipOptions(SuiteOptions):
    suite = "slip"
    object: int = option(
        TRAINING_OBJECTS[1],
        f"object number 1..{len(OBJECTS)} ({' and '.join(map(str, TRAINING_OBJECTS))} the research's "
        f"training objects, {' and '.join(map(str, EXTRA_TRAINING_OBJECTS))} ours, for training only)",
    )
    dynamic: bool = option(False, "the gripper jerks back after the slope, so acceleration starts the slip")
    grasp_camera: bool = option(
        False,
        f"also record observation.images.grasp, a {GRASP_CAMERA_SIZE[0]}x{GRASP_CAMERA_SIZE[1]} side view "
        "of the grasp at every frame (off by default for its cost, measured in the card)",
        scope="collect",
    )
    target: float = option(90.0, "angle (deg) a controlled trial must stop the object at", scope="env")
    loosening_units: int | None = option(
        None, "gripper units opened after the full grasp (default: the calibrated ones)", scope="env"
    )

    def __post_init__(self) -> None:
        get_object(self.object)  # names the valid range
        if not 0 < self.target < 180:
            raise ValueError(f"slip target must be between 0 and 180 degrees, got {self.target}")


GRASP_IMAGE = Feature(
    "observation.images.grasp",
    "video",
    (*GRASP_CAMERA_SIZE, 3),
    None,
    "side view of the grasp along the grip axis (only in datasets collected with grasp_camera=true)",
)


class SlipSuite(Suite):
    name = "slip"
    schema = SCHEMA
    max_steps = int(MAX_SECONDS * FPS)
    options_class = SlipOptions

    def schema_for(self, options: SuiteOptions) -> SuiteSchema:
        if not options.grasp_camera:
            return SCHEMA
        return dataclasses.replace(SCHEMA, features=(*SCHEMA.features, GRASP_IMAGE))

    def build_env(self, options: SlipOptions, render: bool):
        from .env import SlipEnv

        return SlipEnv(
            object=options.object,
            dynamic=options.dynamic,
            target=options.target,
            loosening_units=options.loosening_units,
        )

    def rollout_conditions(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """The research's eight objects, unless one is named: its generalisation protocol (9 and 10
        are training objects, not part of the benchmark)."""
        if "object" in options:
            return [dict(options)]
        return [{**options, "object": index} for index in BENCHMARK_OBJECTS]

    def run_expert(self, seed: int, options: SlipOptions) -> Episode:
        from .env import record_demonstration

        return record_demonstration(seed, options.object, options.dynamic, options.grasp_camera)

    def report_rollouts(self, report, results: list, out) -> None:
        """Final-angle offset from the target per object (the research's Figure 2.9)."""
        import matplotlib.pyplot as plt

        from mmhub.reports import Table

        by_object: dict[int, list] = {}
        for r in results:
            by_object.setdefault(int(r.info["object"]), []).append(r)
        rows, offsets, per_object = [], {}, {}
        for index in sorted(by_object):
            runs = by_object[index]
            offsets[index] = o = np.array([r.info["angle"] - r.info["target"] for r in runs])
            successes = sum(r.success for r in runs)
            per_object[str(index)] = m = {
                "mean_offset_deg": float(o.mean()),
                "std_deg": float(o.std()),
                "mean_abs_offset_deg": float(np.abs(o).mean()),
                "trials": len(runs),
                "successes": successes,
            }
            rows.append(
                [
                    index,
                    get_object(index).name + (" (training)" if index in TRAINING_OBJECTS else ""),
                    len(runs),
                    m["mean_offset_deg"],
                    m["std_deg"],
                    m["mean_abs_offset_deg"],
                    f"{successes}/{len(runs)}",
                    "yes" if abs(m["mean_offset_deg"]) <= TOLERANCE else "no",
                ]
            )
        report.metrics["per_object"] = per_object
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
