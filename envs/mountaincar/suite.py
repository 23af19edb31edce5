"""`mountaincar`: gymnasium's MountainCar-v0, trajectories grouped bottom / middle / top.

As in the research (200 trajectories, three behaviour classes defined by thresholds), a scripted
policy mix produces cars that stay in the valley, swing between the hills without reaching the
top, or reach the top; each episode is described by a templated sentence with synonyms.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, Suite, SuiteOptions, option

BEHAVIOURS = ("bottom", "middle", "top")
ACTIONS = ("push_left", "no_push", "push_right")  # MountainCar-v0's discrete actions 0, 1, 2
VALLEY = -np.pi / 6  # position of the valley floor
GOAL = 0.5  # MountainCar-v0's goal position
BOTTOM_AMPLITUDE = 0.25  # below this swing amplitude (from the valley) the car "stayed at the bottom"
IMAGE_SHAPE = (96, 144, 3)  # gymnasium renders 400x600; keep its aspect ratio, divisible by 8
MAX_STEPS = 200  # MountainCar-v0's time limit

TEMPLATES = {
    "top": [
        "the car {drives|climbs|goes|makes it} {up|all the way up} to the {top|summit|peak} of the "
        "{mountain|hill}",
        "the {car|vehicle|agent} {reaches|gets to|arrives at} the {top|summit|flag} {of the hill|}",
        "{swinging|rocking} {back and forth|between the hills}, the car {reaches|climbs to} the "
        "{top|summit|flag}",
        "the car {builds up|gains} {momentum|speed} and {reaches|makes it to} the {top|goal|flag}",
    ],
    "middle": [
        "the car {swings|rocks|moves} {back and forth|between the hills} but {never reaches|does "
        "not reach|fails to reach} the {top|summit|flag}",
        "the {car|vehicle|agent} {climbs|drives} {part of the way|halfway} up the {hill|mountain} "
        "{and rolls back|but falls back}",
        "the car {oscillates|swings} {in the middle|between the slopes} without {reaching|getting "
        "to} the {top|goal}",
    ],
    "bottom": [
        "the car {stays|remains|sits|waits} {at the bottom|in the valley|near the lowest point}",
        "the {car|vehicle|agent} {barely moves|does not move much|hardly moves} {and stays|staying} "
        "{at the bottom|in the valley}",
        "the car {does not|doesn't} {leave|climb out of} the {valley|bottom}",
    ],
}

SCHEMA = SuiteSchema(
    suite="mountaincar",
    fps=20,
    robot_type="mountain_car",
    description="gymnasium MountainCar-v0 trajectories grouped bottom / middle / top, with "
    "templated descriptions (reward-model data)",
    features=(
        Feature(
            "observation.state", "float32", (2,), ("position", "velocity"), "car position (m) and velocity"
        ),
        Feature(
            "observation.images.overview", "video", IMAGE_SHAPE, None, "gymnasium's rendering of the scene"
        ),
        # one-hot, not a scalar: LeRobot 0.4.4 stores shape-(1,) features as scalars, which its
        # ACT policy cannot consume as an action
        Feature("action", "float32", (3,), ACTIONS, "one-hot push: left, none, right"),
        Feature(
            "annotation.behaviour",
            "int64",
            (1,),
            ("behaviour",),
            "0 bottom, 1 middle, 2 top: the episode's class by its thresholds",
        ),
        Feature(
            "annotation.behaviour_so_far",
            "int64",
            (1,),
            ("behaviour",),
            "the class of the trajectory up to the state this frame's action led to (rises bottom "
            "-> middle -> top; the reward model trains on prefixes with it)",
        ),
        Feature("annotation.progress", "float32", (1,), ("progress",), "frame index / (episode length - 1)"),
    ),
    episode_metadata={
        "behaviour": "bottom / middle / top, from the trajectory's amplitude and goal",
        "intended_behaviour": "the class the scripted policy aimed for",
        "expert_success": "whether the trajectory landed in the intended class",
        "max_amplitude": "largest |position - valley| reached",
        "seed": "the episode's seed",
        "teaching_modality": "scripted (a noisy scripted driver)",
        "variation": "where the start state comes from (gymnasium's reset distribution)",
    },
    runtime_keys={"task": "a sentence describing the behaviour a rollout should show"},
)


@dataclass(frozen=True)
class MountainCarOptions(SuiteOptions):
    suite = "mountaincar"
    behaviour: str = option(
        "top", "the behaviour a rollout is asked for (and succeeds by)", BEHAVIOURS, "env"
    )


class MountainCarSuite(Suite):
    name = "mountaincar"
    schema = SCHEMA
    options_class = MountainCarOptions

    def build_env(self, options: MountainCarOptions, render: bool):
        from .env import MountainCarEnv

        return MountainCarEnv(render=render, behaviour=options.behaviour)

    def run_expert(self, seed: int, options: MountainCarOptions) -> Episode:
        from .env import record_demonstration

        return record_demonstration(seed)
