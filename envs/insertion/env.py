"""The insertion environment (robosuite world, disturbance hooks) and the recorded demonstration."""

from __future__ import annotations

from typing import Any

import numpy as np
from mmhub.envs.common.features import TACTILE

from mmhub.language import describe, instruction_rng
from mmhub.suite import Episode, StepResult, SuiteEnv

from .disturbances import KINDS, PARTNER_GOAL, SAFE_FORCE, Disturbance, PartnerHand
from .expert import EXPERTS
from .suite import CAMERA_SIZES, JOINT_KP, TEMPLATES
from .world import InsertionWorld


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
    """The suite's environment: a partner's hand may take the bracket on a schedule (`disturbances`,
    or `disturb` now), the force in that grip is recorded at every step, and a step whose force
    passes `SAFE_FORCE` stops the rollout as a failure (the robots pushed through the partner)."""

    def __init__(
        self,
        render: bool = False,
        variation: bool = False,
        disturbances: tuple[Disturbance, ...] = (),
        joint_kp: float = JOINT_KP,
        wrench_bias: float = 0.0,
    ) -> None:
        self.render = render
        self.wrench_bias = wrench_bias  # N on every force reading, from each reset on
        cameras = CAMERA_SIZES if render else None
        self.world = InsertionWorld(variation=variation, joint_kp=joint_kp, cameras=cameras)
        self.schedule = tuple(disturbances)
        self.hand: PartnerHand | None = None
        self.stopped = False  # a grip force passed SAFE_FORCE this episode

    def reset(self, seed: int) -> dict[str, Any]:
        self.rng = self.world.start(seed)
        self.steps, self.hand, self._release_at = 0, None, -1
        self.forces: list[float] = []  # the grip force after every step (0 while nobody holds it)
        self.stopped = False
        self.start_pose = self.world.bracket_pose()
        self.task = describe(TEMPLATES, instruction_rng(seed))
        if self.wrench_bias:
            self.offset_readings(wrench=np.tile([self.wrench_bias] * 3 + [0.0] * 3, 2))
        return self.observation()

    def observation(self) -> dict[str, Any]:
        return {**observation(self.world, self.render), "task": self.task}

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (14,) or not np.isfinite(action).all():
            raise ValueError(f"insertion action must be 14 finite values, got shape {action.shape}")
        for planned in self.schedule:
            if planned.start == self.steps:
                self.disturb(planned.kind, planned.duration)
        self.world.act(action[:12], action[12:])
        self.steps += 1
        self.forces.append(self.hand.take_peak() if self.hand is not None else 0.0)
        if self.steps == self._release_at:
            self.world.push("partner", self.world.bracket_body, None)
            self.hand = None
        self.stopped = self.stopped or self.forces[-1] > SAFE_FORCE
        done = self.stopped or self.success()
        info = {"peak_force": max(self.forces), "force_stop": self.stopped, "force_trace": self.forces}
        return StepResult(self.observation(), float(self.success()), done, info)

    def success(self) -> bool:
        """Inserted and released, without ever pushing through the partner."""
        return not self.stopped and self.world.success()

    # --- disturbances ----------------------------------------------------------------------
    def disturb(self, kind: str, steps: int) -> None:
        """A partner's hand takes the bracket now, for `steps` control steps (see `disturbances`)."""
        if kind not in KINDS:
            raise ValueError(f"unknown disturbance {kind!r}; choose from {tuple(KINDS)}")
        if steps < 1:
            raise ValueError(f"{kind} needs at least one step, got {steps}")
        heads_for, speed = KINDS[kind]
        target = {None: None, "start": self.start_pose[0], "goal": PARTNER_GOAL}[heads_for]
        pos, mat = self.world.bracket_pose()
        velocity = self.world.bracket_velocity()
        dt = self.world.model_timestep
        self.hand = PartnerHand(self.world.bracket_body, pos, mat, velocity, target, speed, dt)
        self.world.push("partner", self.world.bracket_body, self.hand)
        self._release_at = self.steps + steps

    def offset_readings(self, wrench: np.ndarray | None = None, joints: np.ndarray | None = None) -> None:
        """Add constant offsets to the wrench (12) or joint (14) readings from now on."""
        if wrench is not None:
            self.world.wrench_offset[:] = np.broadcast_to(wrench, 12)
        if joints is not None:
            self.world.joint_offset[:] = np.broadcast_to(joints, 14)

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


def record_demonstration(seed: int, modality: str, variation: bool, joint_kp: float = JOINT_KP) -> Episode:
    """One expert demonstration of `modality` from `seed`, as a recorded episode."""
    env = InsertionEnv(render=True, variation=variation, joint_kp=joint_kp)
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
