"""`describe`: five bimanual tasks (pick, pour, exchange, open, twist), each episode labelled with a
sentence about what the robots did (the research's Chapter 5 setting, for the captioner).

Both arms may act, and which one did is part of the description. A collection balances the five
tasks and the two arms: episode i does task i mod 5 with the left arm for the first five of every
ten, the right for the next five. The glass in exchange and the jar in pour are held out of training
data, as the research's novel object-action pairs: only `pairs=held_out` records them.
"""

from __future__ import annotations

from dataclasses import dataclass

from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, OptionError, Suite, SuiteOptions, option

from ..common.features import ARM_JOINTS, ARMS, POSE, WRENCH, joint_features, tactile_feature
from .language import FEATURE_SLOTS, HELD_OUT, OBJECTS, TASKS

SLOTS = 5  # scene objects: the acted one, a pour's bowl and up to three distractors
LIDS = ("jar_lid", "saucepan_lid")
IMAGE_SIZE = (144, 256)  # the tabletop's overview camera and resolution
ALL, BOTH = "all", "both"
MAX_ROTATE = 45.0

SCHEMA = SuiteSchema(
    suite="describe",
    fps=20,
    robot_type="dual_ur5e",
    description="two UR5e arms pick, pour, hand over, open a saucepan and unscrew a jar; every episode "
    "is described in a sentence (10 objects in 6 colours; robosuite, MuJoCo)",
    features=(
        *joint_features(),
        Feature(
            "observation.tcp", "float32", (14,), tuple(f"{a}_{p}" for a in ARMS for p in POSE), "both TCPs"
        ),
        Feature(
            "observation.wrench", "float32", (12,), WRENCH, "wrist F/T sensors, zeroed at reset (N, N m)"
        ),
        tactile_feature(ARMS),
        Feature(
            "observation.environment_state",
            "float32",
            (7 * (SLOTS + len(LIDS)),),
            tuple(f"{n}_{p}" for n in (*(f"slot{i}" for i in range(SLOTS)), *LIDS) for p in POSE),
            "object poses (xyz + quaternion wxyz) in scene-slot order, then the jar's and the "
            "saucepan's lids; zeros for what the scene lacks",
        ),
        Feature(
            "observation.images.overview", "video", (*IMAGE_SIZE, 3), None, "overview camera above the table"
        ),
        Feature(
            "action",
            "float32",
            (14,),
            (*ARM_JOINTS, "left_gripper", "right_gripper"),
            "both arms' absolute joint targets (rad), then both gripper commands (-1 open, 1 close)",
        ),
        Feature("annotation.phase", "float32", (1,), ("phase",), "0 at the first frame, 1 at the last"),
        Feature(
            "annotation.features",
            "int64",
            (len(FEATURE_SLOTS),),
            FEATURE_SLOTS,
            "the described features as indices into envs/describe/language.py's value lists "
            "(feature_values decodes them), -1 where the task's description does not state one",
        ),
        Feature(
            "annotation.objects",
            "float32",
            (5 * SLOTS,),
            tuple(f"slot{i}_{c}" for i in range(SLOTS) for c in ("class", "ymin", "xmin", "ymax", "xmax")),
            f"ground truth in the overview image: class id 1..{len(OBJECTS)} (the objects in "
            "envs/describe/language.py order, 0 = empty slot) and box (normalized image coordinates)",
        ),
    ),
    episode_metadata={
        "seed": "the episode's seed",
        "task": "pick, pour, exchange, open or twist",
        "agent": "the arm that acted (exchange: the giver; twist: the one that unscrewed)",
        "object": "the object acted on",
        "target": "pour: the bowl poured into",
        "amount": "pour: little or everything",
        "features": "the described features, by name (action, agent, direction, object, colour, ...)",
        "template": "index of the description's template",
        "objects": "the scene's objects, in slot order",
        "colours": "their colours",
        "held_out": "a novel object-action pair (the glass in exchange, the jar in pour)",
        "options": "lighting, rotate and objects options the episode was recorded with",
        "expert_success": "the task's success predicate on the demonstration",
        "outcome": "what the predicate measured",
        "teaching_modality": "scripted",
    },
    runtime_keys={"task": "the description of what the robots do in this episode"},
)


@dataclass(frozen=True)
class DescribeOptions(SuiteOptions):
    suite = "describe"
    task: str = option(
        ALL,
        "the task; all: the five in turn in a collection, drawn per seed in an environment "
        "(pairs=held_out: exchange and pour)",
        (*TASKS, ALL),
    )
    agent: str = option(
        BOTH,
        "the arm that acts; both: each for a round of tasks in a collection, drawn per seed",
        (*ARMS, BOTH),
    )
    object: str = option(
        "any", "the object acted on (any: one the task acts on, drawn per scene)", (*OBJECTS, "any")
    )
    pairs: str = option(
        "train",
        "held_out: only the novel object-action pairs the research kept out of training (the glass "
        "in exchange, the jar in pour), for the generalization test",
        ("train", "held_out"),
    )
    lighting: str = option(
        "default", "random: light colour, direction, intensity per episode", ("default", "random")
    )
    rotate: float = option(
        0.0,
        f"the acted object turned by up to this many degrees either way (0-{MAX_ROTATE:g}), and the "
        "grasps from above with it",
    )
    objects: str = option(
        "known", "novel: geometric variants of every object, in the same colours", ("known", "novel")
    )

    def __post_init__(self) -> None:
        if not 0 <= self.rotate <= MAX_ROTATE:
            raise OptionError(f"describe rotate must be within 0-{MAX_ROTATE:g} degrees, got {self.rotate}")
        if self.pairs == "held_out" and self.task not in (*HELD_OUT, ALL):
            raise OptionError(
                f"describe pairs=held_out has only {sorted(HELD_OUT)} tasks; got task={self.task}"
            )
        if self.object == "any":
            return
        if self.task == ALL:
            raise OptionError(f"describe object={self.object} needs one task (task=...), not all five")
        held_out = self.pairs == "held_out"
        if HELD_OUT.get(self.task) == self.object and not held_out:
            raise OptionError(
                f"the {self.object} in {self.task} is held out of training data (a novel object-action "
                "pair of the generalization test); record it with pairs=held_out"
            )
        from .scene import SceneError, objects_for

        try:
            allowed = objects_for(self.task, held_out)
        except SceneError as error:
            raise OptionError(str(error)) from None
        if self.object not in allowed:
            split = "tests (pairs=held_out)" if held_out else "acts"
            raise OptionError(f"describe {self.task} {split} on {allowed}; got object={self.object}")

    def tasks(self) -> tuple[str, ...]:
        """The tasks a collection with these options cycles through."""
        if self.task != ALL:
            return (self.task,)
        return tuple(HELD_OUT) if self.pairs == "held_out" else TASKS


class DescribeSuite(Suite):
    name = "describe"
    schema = SCHEMA
    options_class = DescribeOptions
    max_steps = 600  # 1.5x the longest demonstration (a twist, about 380 steps)

    def build_env(self, options: DescribeOptions, render: bool):
        from .env import DescribeEnv

        return DescribeEnv(render=render, **env_settings(options))

    def episode_job(self, base_seed: int, index: int, options: dict) -> tuple[int, dict]:
        """Episode `index` does task index mod (number of tasks), each arm in turn for a round."""
        from mmhub.collect import episode_seed

        parsed = self.options(options, "collect")
        tasks, overrides = parsed.tasks(), {}
        if parsed.task == ALL:
            overrides["task"] = tasks[index % len(tasks)]
        if parsed.agent == BOTH:
            overrides["agent"] = ARMS[(index // len(tasks)) % 2]
        return episode_seed(base_seed, index), overrides

    def run_expert(self, seed: int, options: DescribeOptions) -> Episode:
        from .env import record_demonstration

        return record_demonstration(seed, options)


def env_settings(options: DescribeOptions) -> dict:
    """The environment's keyword arguments for `options`."""
    values = options.to_dict("env")
    return {
        **{k: values[k] for k in ("task", "agent", "lighting", "rotate", "objects")},
        "held_out": values["pairs"] == "held_out",
        "object": None if values["object"] == "any" else values["object"],
    }
