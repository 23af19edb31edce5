"""`tabletop`: pick one of up to two cups holding balls, then pour a little or everything into one
of up to four bowls, as the instruction says (the research's instruction-following setting).

A task is a pick followed by a pour from where the pick ended; each sub-task is its own episode
with its own instruction, and consecutive episodes 2k (pick) and 2k+1 (pour) share scene k (its
seed is in both episodes' metadata). One arm acts; the other is parked out of the camera's view.
"""

from __future__ import annotations

from dataclasses import dataclass

from mmhub.envs.common.features import ARMS, POSE, WRENCH, joint_features, tactile_feature

from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, OptionError, Suite, SuiteOptions, option

from .objects import NUM_CLASSES

SLOTS = 6  # at most 6 objects in a scene; per-object features are padded to this many slots
IMAGE_SIZE = (144, 256)  # overview camera (height, width); see scripts/bench_tabletop.py
SUBTASKS = ("pick", "pour")
VIEWS = "views"  # a collection mode for the detector (envs/tabletop/views.py), not a sub-task
ARM_STATE = tuple(f"{j}" for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3"))

SCHEMA = SuiteSchema(
    suite="tabletop",
    fps=20,
    robot_type="dual_ur5e",
    description="one UR5e picks the cup an instruction names and pours a little or everything into the "
    "named bowl (20 bowls, 3 cups, balls; robosuite, MuJoCo)",
    features=(
        Feature(
            "observation.state",
            "float32",
            (7,),
            (*ARM_STATE, "gripper_opening"),
            "the acting arm's 6 joint positions (rad) and its gripper opening (m)",
        ),
        joint_features()[1],
        Feature(
            "observation.tcp", "float32", (14,), tuple(f"{a}_{p}" for a in ARMS for p in POSE), "both TCPs"
        ),
        Feature(
            "observation.wrench", "float32", (12,), WRENCH, "wrist F/T sensors, zeroed at reset (N, N m)"
        ),
        tactile_feature(),
        Feature(
            "observation.environment_state",
            "float32",
            (7 * SLOTS,),
            tuple(f"slot{i}_{p}" for i in range(SLOTS) for p in POSE),
            "object poses (xyz + quaternion wxyz) in scene-slot order, zeros for empty slots",
        ),
        Feature(
            "observation.images.overview", "video", (*IMAGE_SIZE, 3), None, "overview camera above the table"
        ),
        Feature(
            "action",
            "float32",
            (7,),
            (*ARM_STATE, "gripper"),
            "the acting arm's absolute joint targets (rad), then its gripper command (-1 open, 1 close)",
        ),
        Feature("annotation.phase", "float32", (1,), ("phase",), "0 at the first frame, 1 at the last"),
        Feature(
            "annotation.target", "int64", (1,), ("slot",), "scene slot of the object the instruction names"
        ),
        Feature(
            "annotation.objects",
            "float32",
            (5 * SLOTS,),
            tuple(f"slot{i}_{c}" for i in range(SLOTS) for c in ("class", "ymin", "xmin", "ymax", "xmax")),
            f"ground truth in the overview image: class id 1..{NUM_CLASSES} (0 = empty slot) and box "
            "(normalized image coordinates) per slot",
        ),
    ),
    episode_metadata={
        "seed": "the episode's seed",
        "scene_seed": "the scene's seed: the pick and the pour of one task share it",
        "subtask": "pick or pour",
        "target": "class name of the object the instruction names",
        "target_class": "its class id",
        "cup": "the cup picked (and poured from)",
        "amount": "pour: little or everything",
        "features": "which of colour / size / shape the instruction names (C, S, F combination)",
        "objects": "class names of the scene's objects, in slot order",
        "words": "train or test vocabulary, or free_form sentences",
        "lighting": "default or random",
        "arm": "the acting arm",
        "template": "index of the instruction's template",
        "expert_success": "the sub-task's success predicate on the demonstration",
        "delivered_fraction": "pour: fraction of the cup's balls that left it",
        "fraction_in_target": "pour: fraction of the poured balls inside the target bowl",
        "teaching_modality": "scripted",
    },
    runtime_keys={
        "task": "the instruction of the sub-task",
        "balls_left": "per object slot, how many of the cup's balls have left it (0 for a bowl or an "
        "empty slot): privileged state for scripted policies such as the oracle; not recorded",
    },
)


@dataclass(frozen=True)
class TabletopOptions(SuiteOptions):
    suite = "tabletop"
    subtask: str = option(
        "pick",
        "the sub-task (a pour starts where the expert's pick ended; sequence: the pick, then the "
        "pour, in one episode); collect alternates pick and pour, eval runs all three; views "
        "(collect only): 24 kinematically posed frames per scene, the detector's training data",
        (*SUBTASKS, "sequence", VIEWS),
    )
    arm: str = option("left", "the arm that acts; the other parks", ARMS)
    lighting: str = option(
        "default", "random: light colour, direction, intensity per episode", ("default", "random")
    )
    words: str = option(
        "train",
        "test: instructions use only the held-out test words; free_form: the free-form sentences of "
        "dataset_cards/tabletop_free_form.txt",
        ("train", "test", "free_form"),
    )


class TabletopSuite(Suite):
    name = "tabletop"
    schema = SCHEMA
    options_class = TabletopOptions
    max_steps = 300  # 1.5x the longest demonstrated sub-task (about 190 steps)

    def step_limit(self, options: dict) -> int:
        return 2 * self.max_steps if options.get("subtask") == "sequence" else self.max_steps

    def build_env(self, options: TabletopOptions, render: bool):
        from .env import TabletopEnv

        if options.subtask == VIEWS:
            raise OptionError(
                "tabletop subtask 'views' only collects detector frames; run pick, pour or sequence"
            )
        return TabletopEnv(render=render, **options.to_dict("env"))

    def rollout_conditions(self, options: dict) -> list[dict]:
        """The pick, the pour and the sequence, unless a sub-task is named (the research's Table 4.3)."""
        if "subtask" in options:
            return [dict(options)]
        return [{**options, "subtask": subtask} for subtask in (*SUBTASKS, "sequence")]

    def report_rollouts(self, report, results: list, out) -> None:
        """Pick / Pour / Seq / Dtc / PIn / QDif / Dst, and pour success by the features naming the bowl."""
        from mmhub.reports import Table

        from .scoring import COLUMNS, FEATURE_COLUMNS, feature_row, table_row, task_scores

        scores = task_scores((r.options.get("subtask", "pick"), r.success, r.info) for r in results)
        report.metrics["tabletop"] = scores
        counts = ", ".join(f"{n} {k}" for k, n in scores["counts"].items() if n)
        report.tables.append(Table(f"Tabletop tasks ({counts} rollouts)", list(COLUMNS), [table_row(scores)]))
        report.tables.append(
            Table(
                "Pour success by the features naming the bowl (rollouts)",
                list(FEATURE_COLUMNS),
                [feature_row(scores)],
            )
        )

    def counterfactual_descriptions(self, record: dict) -> dict[str, tuple[str, str]]:
        """Quantity, shape, picking and action (the research's Fig. 6.5), for a pick or a pour."""
        if record.get("subtask") not in ("pick", "pour"):
            return {}
        from .counterfactuals import counterfactual_descriptions

        return counterfactual_descriptions(record)

    def scene_alternatives(self, record: dict, rng) -> list[str]:
        """A pick of each other cup; a pour into each other bowl and of the other amount."""
        if record.get("subtask") not in ("pick", "pour"):
            return []
        from .counterfactuals import scene_alternatives

        return scene_alternatives(record, rng)

    def episode_job(self, base_seed: int, index: int, options: dict) -> tuple[int, dict]:
        """Episodes 2k and 2k+1 are the pick and the pour of scene k (they share its seed); with
        subtask=views every episode is a scene of its own."""
        from mmhub.collect import episode_seed

        if options.get("subtask") == VIEWS:
            return episode_seed(base_seed, index), {}
        return episode_seed(base_seed, index // 2), {"subtask": SUBTASKS[index % 2]}

    def run_expert(self, seed: int, options: TabletopOptions) -> Episode:
        if options.subtask == VIEWS:
            from .views import record_views

            return record_views(seed, options)
        from .env import record_demonstration

        return record_demonstration(seed, options)
