"""MountainCar-v0 as a suite environment (gymnasium, rendered through pygame) and the scripted drivers."""

from __future__ import annotations

import os
import warnings
from typing import Any

# gymnasium renders through pygame: no display, no sound card on these machines
os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
warnings.filterwarnings("ignore", message="pkg_resources is deprecated", category=UserWarning)

import cv2  # noqa: E402
import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from mmhub.language import describe, instruction_rng  # noqa: E402
from mmhub.suite import Episode, StepResult, SuiteEnv  # noqa: E402

from .suite import BEHAVIOURS, BOTTOM_AMPLITUDE, GOAL, IMAGE_SHAPE, MAX_STEPS, TEMPLATES, VALLEY  # noqa: E402


def classify(positions: np.ndarray) -> str:
    """The research's threshold classes: reached the goal, swung far, or stayed in the valley."""
    if positions.max() >= GOAL:
        return "top"
    if np.abs(positions - VALLEY).max() >= BOTTOM_AMPLITUDE:
        return "middle"
    return "bottom"


def classes_so_far(positions: np.ndarray) -> np.ndarray:
    """Per frame, the class of the trajectory up to and including it (indices into BEHAVIOURS):
    it only rises, bottom -> middle -> top, and its last value is the episode's class."""
    amplitude = np.maximum.accumulate(np.abs(positions - VALLEY))
    reached = np.maximum.accumulate(positions) >= GOAL
    return np.where(reached, 2, np.where(amplitude >= BOTTOM_AMPLITUDE, 1, 0)).astype(np.int64)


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
        # the first swing's direction: pumping with the velocity alone always starts to the right,
        # and then no demonstration shows the often shorter way up that starts to the left
        self.lead, self.leading = float(rng.choice([-1.0, 1.0])), True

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
        if self.leading and velocity * self.lead <= 0:
            return self.lead
        self.leading = False
        return 1.0 if velocity >= 0 else -1.0  # pump energy with the velocity


def _discrete(action: np.ndarray) -> int:
    """MountainCar-v0's push from a one-hot or from a policy's scores: the largest."""
    return int(np.argmax(np.asarray(action).reshape(-1)))


class MountainCarEnv(SuiteEnv):
    """MountainCar-v0 asked for one behaviour: `task` describes it, success is landing in its class."""

    def __init__(self, render: bool = False, behaviour: str = "top") -> None:
        self.render = render
        self.behaviour = behaviour
        self.env = gym.make("MountainCar-v0", render_mode="rgb_array" if render else None)
        self._positions: list[float] = []
        self.task = ""

    def _observation(self, state: np.ndarray) -> dict[str, Any]:
        self._positions.append(float(state[0]))
        obs: dict[str, Any] = {"observation.state": np.asarray(state, dtype=np.float32), "task": self.task}
        if self.render:
            frame = self.env.render()
            size = (IMAGE_SHAPE[1], IMAGE_SHAPE[0])
            obs["observation.images.overview"] = cv2.resize(frame, size, interpolation=cv2.INTER_AREA)
        return obs

    def reset(self, seed: int) -> dict[str, Any]:
        state, _ = self.env.reset(seed=seed)
        self._positions = []
        self.task = describe(TEMPLATES[self.behaviour], instruction_rng(seed))
        return self._observation(state)

    def step(self, action: np.ndarray) -> StepResult:
        state, reward, terminated, truncated, info = self.env.step(_discrete(action))
        return StepResult(self._observation(state), float(reward), terminated or truncated, info)

    def executed_action(self, action: np.ndarray) -> np.ndarray:
        return np.eye(3, dtype=np.float32)[_discrete(action)]

    def success(self) -> bool:
        return bool(self._positions) and classify(np.asarray(self._positions)) == self.behaviour

    def close(self) -> None:
        self.env.close()


def record_demonstration(seed: int) -> Episode:
    """One scripted driver's trajectory from `seed`, described by the class it landed in."""
    # not default_rng(seed): gymnasium draws the start position from that very generator, so the
    # driver's first draw (its noise) would equal the start position's and tie the two together
    rng = np.random.default_rng([seed, 1])
    intended = BEHAVIOURS[seed % len(BEHAVIOURS)]  # classes balanced in expectation over seeds
    driver = ScriptedDriver(intended, rng)
    env = MountainCarEnv(render=True, behaviour=intended)
    obs = env.reset(seed=seed)
    if intended == "bottom":  # start near the valley floor so damping keeps it there
        env.env.unwrapped.state = np.array([VALLEY + rng.uniform(-0.08, 0.08), 0.0])
        env._positions.clear()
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
    positions = np.array([o["observation.state"][0] for o in observations] + [obs["observation.state"][0]])
    behaviour = classify(positions)
    task = describe(TEMPLATES[behaviour], rng)
    n = len(observations)
    so_far = classes_so_far(positions)[1:]  # frame i: up to the state its action led to
    frames = [
        {
            **o,
            "action": a,
            "annotation.behaviour": np.array([BEHAVIOURS.index(behaviour)], dtype=np.int64),
            "annotation.behaviour_so_far": so_far[i : i + 1],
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
