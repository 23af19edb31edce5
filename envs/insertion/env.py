"""The insertion environment (robosuite world, disturbance hooks) and the recorded demonstration."""

from __future__ import annotations

from typing import Any

import numpy as np
from mmhub.envs.common.features import TACTILE

from mmhub.language import describe, instruction_rng
from mmhub.suite import Episode, StepResult, SuiteEnv

from .expert import EXPERTS
from .suite import CAMERA_SIZES, TEMPLATES
from .world import InsertionWorld, spring


def observation(world: InsertionWorld, images: bool) -> dict[str, np.ndarray]:
    """The world's readings as schema features."""
    readings = world.observe()
    obs = {
        "observation.state": readings["joints"],
        "observation.joints": readings["joints"],
        "observation.tcp": readings["tcp"],
        "observation.environment_state": world.bracket_state(),
        "observation.wrench": readings["wrench"],
        "observation.tactile": readings["tactile"][: len(TACTILE)],
    }
    obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
    if images:
        obs.update({f"observation.images.{name}": img for name, img in world.images().items()})
    return obs


class InsertionEnv(SuiteEnv):
    """The suite's environment with the disturbance hooks of the evaluation protocol."""

    def __init__(self, render: bool = False, variation: bool = False) -> None:
        self.render = render
        self.world = InsertionWorld(variation=variation, cameras=CAMERA_SIZES if render else None)
        self._timers: dict[str, int] = {}

    def reset(self, seed: int) -> dict[str, Any]:
        self.rng = self.world.start(seed)
        self._timers.clear()
        self.start_pose = self.world.bracket_pose()
        self.task = describe(TEMPLATES, instruction_rng(seed))
        return self.observation()

    def observation(self) -> dict[str, Any]:
        return {**observation(self.world, self.render), "task": self.task}

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (14,) or not np.isfinite(action).all():
            raise ValueError(f"insertion action must be 14 finite values, got shape {action.shape}")
        self.world.act(action[:12], action[12:])
        for name in list(self._timers):
            self._timers[name] -= 1
            if self._timers[name] <= 0:
                del self._timers[name]
                self.world.push(name, self.world.bracket_body, None)
        done = self.success()
        return StepResult(self.observation(), float(done), done, {})

    def success(self) -> bool:
        return self.world.success()

    # --- disturbances ----------------------------------------------------------------------
    def hold(self, steps: int, stiffness: float = 4000.0) -> None:
        """Someone holds the bracket still where it is for `steps` control steps (external force)."""
        pos, mat = self.world.bracket_pose()
        self._disturb("hold", steps, spring(self.world.bracket_body, pos, mat, stiffness, 80.0))

    def pull_back(self, steps: int, stiffness: float = 300.0) -> None:
        """Someone pulls the bracket back toward its start pose for `steps` control steps."""
        self._disturb("pull_back", steps, spring(self.world.bracket_body, *self.start_pose, stiffness, 30.0))

    def offset_readings(self, wrench: np.ndarray | None = None, joints: np.ndarray | None = None) -> None:
        """Add constant offsets to the wrench (12) or joint (14) readings from now on."""
        if wrench is not None:
            self.world.wrench_offset[:] = np.broadcast_to(wrench, 12)
        if joints is not None:
            self.world.joint_offset[:] = np.broadcast_to(joints, 14)

    def _disturb(self, name: str, steps: int, wrench) -> None:
        if steps < 1:
            raise ValueError(f"{name} needs at least one step, got {steps}")
        self._timers[name] = steps
        self.world.push(name, self.world.bracket_body, wrench)

    def close(self) -> None:
        self.world.close()


def run_demonstration(env: InsertionEnv, modality: str, seed: int) -> tuple[list, list, Any]:
    """Reset `env` and let the `modality` expert act: its (observations, actions), and the expert."""
    obs = env.reset(seed)
    expert = EXPERTS[modality](env.world, env.rng)
    observations, actions = [], []
    for _ in range(expert.max_steps):
        command = expert.step()
        if command is None:
            break
        action = np.concatenate(command).astype(np.float32)
        observations.append(obs)
        actions.append(action)
        obs = env.step(action).observation
    return observations, actions, expert


def record_demonstration(seed: int, modality: str, variation: bool) -> Episode:
    """One expert demonstration of `modality` from `seed`, as a recorded episode."""
    env = InsertionEnv(render=True, variation=variation)
    try:
        observations, actions, expert = run_demonstration(env, modality, seed)
        success = env.success()
        start_xy = env.start_pose[0][:2]
    finally:
        env.close()
    n = len(observations)
    frames = [
        {
            **o,
            "action": a,
            "annotation.phase": np.array([i / max(n - 1, 1)], dtype=np.float32),
        }
        for i, (o, a) in enumerate(zip(observations, actions, strict=True))
    ]
    metadata = {
        "seed": seed,
        "teaching_modality": modality,
        "variation": variation,
        "expert_success": bool(success),
        "attempts": expert.plan.attempts,
        "aim_error_mm": round(float(np.linalg.norm(expert.style.aim_error)) * 1000, 2),
        "start_xy": [round(float(v), 4) for v in start_xy],
    }
    return Episode(frames, metadata)
