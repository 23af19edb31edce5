"""`insertion`: both arms carry a bracket with four grommets onto four pegs (bimanual insertion).

As in the research: the arms start holding the bracket lifted above the table (a predefined
grasp and lift, after which the F/T sensors are zeroed); demonstrations come from a space-mouse
operator (`teleop`) or a demonstrator guiding the bracket by hand (`kinesthetic`); the start pose
is fixed or varied within +-3 cm in x and y. Success: all four grommets down on their pegs and
both grippers open.
"""

from __future__ import annotations

from dataclasses import dataclass

from mmhub.envs.common.features import ARM_JOINTS, ARMS, POSE, WRENCH, joint_features, tactile_feature

from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, OptionError, Suite, SuiteOptions, option

MODALITIES = ("teleop", "kinesthetic")  # the experts of `expert.EXPERTS`
# the arms' joint position gain: about 0.6 kN/m at the bracket along x and y (150, the other robot
# suites' gain, gave 1.7-2.1 kN/m in a probe), softer than a partner's firm grip (1.5 kN/m), as a
# collaborative arm in contact is; the experts still succeed (scripts/eval_insertion_expert.py)
JOINT_KP = 40.0
CAMERA_SIZES = {"agentview": (96, 128), "wrist_left": (64, 64), "wrist_right": (64, 64)}
TEMPLATES = [
    "insert the bracket onto the four pegs",
    "{put|place|lower|set} the bracket {onto|on|down on} the {four|} pegs",
    "{fit|slide} the {bracket's|} {grommets|holes} over the {four|} pegs",
    "{mount|seat} the bracket on the pegs",
]
SCHEMA = SuiteSchema(
    suite="insertion",
    fps=20,
    robot_type="dual_ur5e",
    description="two UR5e arms carry a bracket with four grommets onto four pegs (robosuite, MuJoCo)",
    features=(
        *joint_features(),
        Feature(
            "observation.tcp",
            "float32",
            (14,),
            tuple(f"{a}_{p}" for a in ARMS for p in POSE),
            "tool centre points, world frame: xyz (m) + quaternion wxyz, left then right",
        ),
        Feature(
            "observation.environment_state",
            "float32",
            (7,),
            tuple(f"bracket_{p}" for p in POSE),
            "bracket pose, world frame",
        ),
        Feature(
            "observation.wrench",
            "float32",
            (12,),
            WRENCH,
            "wrist F/T sensors in their own frames (N, N m), zeroed after the lift",
        ),
        tactile_feature(),
        *(
            Feature(f"observation.images.{name}", "video", (*size, 3), None, f"{name} camera")
            for name, size in CAMERA_SIZES.items()
        ),
        Feature(
            "action",
            "float32",
            (14,),
            ARM_JOINTS + ("left_gripper", "right_gripper"),
            "absolute arm joint targets (rad), then gripper commands (-1 open, 1 close)",
        ),
        Feature("annotation.phase", "float32", (1,), ("phase",), "0 at the first frame, 1 at the last"),
    ),
    episode_metadata={
        "seed": "the episode's seed",
        "teaching_modality": "teleop (space mouse) or kinesthetic (hand guiding)",
        "variation": "whether the start pose was varied within +-3 cm in x and y",
        "expert_success": "all four grommets seated and both grippers open at the end",
        "attempts": "lowering attempts (a demo that lands on a peg top backs off and tries again)",
        "aim_error_mm": "the demonstrator's initial misalignment",
        "start_xy": "bracket centre at the start (m, world frame)",
    },
    runtime_keys={"task": "the instruction, drawn from the templates by the episode seed"},
)


@dataclass(frozen=True)
class InsertionOptions(SuiteOptions):
    suite = "insertion"
    modality: str = option(
        "teleop", "teaching modality of the demonstrations", MODALITIES, "collect", "teaching modality"
    )
    variation: bool = option(False, "vary the start pose within +-3 cm in x and y")
    joint_kp: float = option(
        JOINT_KP,
        "joint position gain of both arms (robosuite JOINT_POSITION kp): how compliant they are in contact; "
        "40 is about 0.6 kN/m at the bracket along x and y, 150 about 1.8 kN/m",
    )
    disturb: str = option(
        "",
        "a partner's hand on the bracket, KIND@STEP:DURATION[,...] with KIND hold, pull_back, slow or "
        "fast (envs/insertion/disturbances.py); a grip force over the safe force fails the rollout",
        scope="env",
    )
    wrench_bias: float = option(
        0.0,
        "a constant bias (N) on every force reading of both wrist F/T sensors, as a sensor off its tare",
        scope="env",
    )

    def __post_init__(self) -> None:
        from .disturbances import DisturbanceError, parse_disturbances

        try:
            parse_disturbances(self.disturb)
        except DisturbanceError as error:
            raise OptionError(f"insertion disturb: {error}") from None
        if not 5.0 <= self.joint_kp <= 1000.0:
            raise OptionError(f"insertion joint_kp must be within 5-1000, got {self.joint_kp}")


class InsertionSuite(Suite):
    name = "insertion"
    schema = SCHEMA
    options_class = InsertionOptions
    max_steps = 600  # teleop demonstrations take about 210 steps, kinesthetic 110

    def build_env(self, options: InsertionOptions, render: bool):
        from .disturbances import parse_disturbances
        from .env import InsertionEnv

        disturbances = parse_disturbances(options.disturb)
        return InsertionEnv(render, options.variation, disturbances, options.joint_kp, options.wrench_bias)

    def report_rollouts(self, report, results: list, out) -> None:
        """Under a disturbance: the partner's grip force through every rollout and its peaks."""
        from mmhub.reports import Table

        from .disturbances import SAFE_FORCE
        from .report import force_figure, peak_force_row

        groups: dict[str, list] = {}
        for r in results:
            if r.options.get("disturb"):
                groups.setdefault(r.options["disturb"], []).append(r)
        if not groups:
            return
        report.tables.append(
            Table(
                f"Interaction force at the bracket (the partner's grip; safe force {SAFE_FORCE:g} N)",
                ["disturbance", "rollouts", "force stops", "mean peak (N)", "largest peak (N)"],
                [[label, *peak_force_row(group)] for label, group in groups.items()],
            )
        )
        caption = "Partner's grip force per rollout (green: success, red: failure; dashed: safe force)"
        report.add_figure(out, "interaction_force.png", caption, force_figure(groups))

    def run_expert(self, seed: int, options: InsertionOptions) -> Episode:
        from .env import record_demonstration

        return record_demonstration(seed, options.modality, options.variation, options.joint_kp)
