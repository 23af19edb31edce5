"""`mountaincar`: gymnasium's MountainCar-v0, trajectories grouped bottom / middle / top.

As in the research (200 trajectories, three behaviour classes defined by thresholds), a scripted
policy mix produces cars that stay in the valley, swing between the hills without reaching the
top, or reach the top; each episode is described by a templated sentence with synonyms.
"""

from __future__ import annotations

import os
import warnings
from typing import Any

# gymnasium renders through pygame: no display, no sound card on these machines
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
warnings.filterwarnings("ignore", message="pkg_resources is deprecated", category=UserWarning)

import cv2  # noqa: E402
import gymnasium as gym
import numpy as np

from mmhub.language import describe
from mmhub.registry import SUITES
from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, StepResult, Suite, SuiteEnv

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
        Feature("annotation.progress", "float32", (1,), ("progress",), "frame index / (episode length - 1)"),
    ),
    episode_metadata={
        "behaviour": "bottom / middle / top, from the trajectory's amplitude and goal",
        "intended_behaviour": "the class the scripted policy aimed for",
        "expert_success": "whether the trajectory landed in the intended class",
        "max_amplitude": "largest |position - valley| reached",
        "seed": "the episode's seed",
    },
)


def classify(positions: np.ndarray) -> str:
    """The research's threshold classes: reached the goal, swung far, or stayed in the valley."""
    if positions.max() >= GOAL:
        return "top"
    if np.abs(positions - VALLEY).max() >= BOTTOM_AMPLITUDE:
        return "middle"
    return "bottom"


def _right_turning_point(position: float, velocity: float) -> float:
    """Where the car would stop climbing on the right if nobody pushed (energy conservation)."""
    energy = 0.5 * velocity**2 + 0.0025 / 3 * np.sin(3 * position)
    return float(np.arcsin(np.clip(3 * energy / 0.0025, -1, 1)) / 3)


class ScriptedDriver:
    """A noisy scripted policy aiming for one behaviour class; actions in {-1, 0, 1}."""

    def __init__(self, behaviour: str, rng: np.random.Generator) -> None:
        self.behaviour = behaviour
        self.rng = rng
        self.noise = rng.uniform(0.0, 0.25)  # chance of a random push, so demos differ
        self.hesitation = int(rng.integers(0, 15))  # steps of doing nothing at the start
        self.target = rng.uniform(-0.2, 0.25)  # right turning point a `middle` car aims for
        self.pumping = True

    def __call__(self, step: int, position: float, velocity: float) -> float:
        if step < self.hesitation:
            return 0.0
        if self.behaviour == "bottom":
            push = -np.sign(velocity)  # damp the motion; occasional pokes keep it alive
            return float(push if self.rng.random() > 0.3 else self.rng.integers(-1, 2))
        if self.rng.random() < self.noise:
            return float(self.rng.integers(-1, 2))
        if self.behaviour == "middle":
            if self.pumping and _right_turning_point(position, velocity) >= self.target:
                self.pumping = False  # enough energy; coast from now on (there is no friction)
            if not self.pumping:
                # hold the swing below the goal, and keep it above the bottom threshold
                if _right_turning_point(position, velocity) > self.target + 0.05:
                    return float(-np.sign(velocity))
                return 0.0
        return 1.0 if velocity >= 0 else -1.0  # pump energy with the velocity


class MountainCarEnv(SuiteEnv):
    def __init__(self, render: bool = False) -> None:
        self.render = render
        self.env = gym.make("MountainCar-v0", render_mode="rgb_array" if render else None)
        self._position = 0.0

    def _observation(self, state: np.ndarray) -> dict[str, np.ndarray]:
        self._position = float(state[0])
        obs = {"observation.state": np.asarray(state, dtype=np.float32)}
        if self.render:
            frame = self.env.render()
            size = (IMAGE_SHAPE[1], IMAGE_SHAPE[0])
            obs["observation.images.overview"] = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
        return obs

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        state, _ = self.env.reset(seed=seed)
        return self._observation(state)

    def step(self, action: np.ndarray) -> StepResult:
        discrete = int(np.argmax(np.asarray(action).reshape(-1)))  # a one-hot, or a policy's scores
        state, reward, terminated, truncated, info = self.env.step(discrete)
        return StepResult(self._observation(state), float(reward), terminated or truncated, info)

    def success(self) -> bool:
        return self._position >= GOAL

    def close(self) -> None:
        self.env.close()


@SUITES.register("mountaincar")
class MountainCarSuite(Suite):
    name = "mountaincar"
    schema = SCHEMA

    def make_env(self, render: bool = False, **options: Any) -> MountainCarEnv:
        if options:
            raise ValueError(f"mountaincar takes no options, got {sorted(options)}")
        return MountainCarEnv(render=render)

    def record_episode(self, seed: int, **options: Any) -> Episode:
        rng = np.random.default_rng(seed)
        intended = BEHAVIOURS[seed % len(BEHAVIOURS)]  # classes balanced in expectation over seeds
        driver = ScriptedDriver(intended, rng)
        env = self.make_env(render=True, **options)
        obs = env.reset(seed=seed)
        if intended == "bottom":  # start near the valley floor so damping keeps it there
            env.env.unwrapped.state = np.array([VALLEY + rng.uniform(-0.08, 0.08), 0.0])
            obs = env._observation(env.env.unwrapped.state)
        observations, actions = [], []
        for step in range(MAX_STEPS):
            position, velocity = obs["observation.state"]
            action = np.eye(3, dtype=np.float32)[int(driver(step, position, velocity)) + 1]
            observations.append(obs)
            actions.append(action)
            result = env.step(action)
            obs = result.observation
            if result.done:
                break
        env.close()
        positions = np.array(
            [o["observation.state"][0] for o in observations] + [obs["observation.state"][0]]
        )
        behaviour = classify(positions)
        task = describe(TEMPLATES[behaviour], rng)
        n = len(observations)
        frames = [
            {
                **o,
                "action": a,
                "annotation.behaviour": np.array([BEHAVIOURS.index(behaviour)], dtype=np.int64),
                "annotation.progress": np.array([i / max(n - 1, 1)], dtype=np.float32),
                "task": task,
            }
            for i, (o, a) in enumerate(zip(observations, actions, strict=True))
        ]
        metadata = {
            "seed": seed,
            "behaviour": behaviour,
            "intended_behaviour": intended,
            "expert_success": behaviour == intended,
            "max_amplitude": float(np.abs(positions - VALLEY).max()),
            "teaching_modality": "scripted",
            "variation": "gymnasium reset distribution",
        }
        return Episode(frames, metadata)
