"""The describe environment (one task per episode, either arm acting) and the recorded demonstration.

An episode is one task on one scene: the overview image at every frame (so its first and last
frames are the pre- and post-action images), both robots' joints and grippers, and in `task` the
description of what the robots did, drawn from the task's templates. The action is both arms'
joint targets and both gripper commands.
"""

from __future__ import annotations

import atexit
from typing import Any

import numpy as np

from mmhub.language import instruction_rng
from mmhub.suite import Episode, StepResult, SuiteEnv

from ..common.features import ARMS, other_arm
from ..common.world import GRIPPER_OPEN, executed_arm_action, gripper_command
from .expert import DescribeExpert
from .language import HELD_OUT, TASKS, Description, describe, feature_codes
from .scene import ScenePlan, sample_scene
from .success import outcome
from .suite import ALL, BOTH, IMAGE_SIZE, LIDS, SLOTS, env_settings
from .world import DescribeWorld

SETTLE_STEPS = 5  # control steps for the objects and balls to come to rest after placement
END_STEPS = 10  # the expert holds still this long at the end: balls and lids come to rest


class DescribeEnv(SuiteEnv):
    """One describe task on a sampled scene; `held_out` draws the generalization test's pairs.
    With task "all" (agent "both") each reset draws the task (the arm) from its seed."""

    def __init__(self, render: bool = False, objects: str = "known", **settings: Any) -> None:
        self.render = render
        self.world = DescribeWorld(objects=objects, cameras={"overview": IMAGE_SIZE} if render else None)
        self.configure(**settings)

    def configure(
        self,
        task: str = "pick",
        agent: str = "left",
        lighting: str = "default",
        rotate: float = 0.0,
        held_out: bool = False,
        object: str | None = None,  # noqa: A002 - the option's name
    ) -> None:
        """What the next resets draw (the world's geometry, known or novel objects, stays)."""
        self.tasks, self.agents, self.lighting = task, agent, lighting
        self.rotate, self.held_out, self.acted = rotate, held_out, object

    def reset(self, seed: int) -> dict[str, Any]:
        world = self.world
        rng = world.start(seed)
        choice = np.random.default_rng([seed, 2])  # apart from the scene's draws
        tasks = (tuple(HELD_OUT) if self.held_out else TASKS) if self.tasks == ALL else (self.tasks,)
        self.task = tasks[int(choice.integers(len(tasks)))]
        self.agent = ARMS[int(choice.integers(2))] if self.agents == BOTH else self.agents
        bases = {arm: world.base_xy(arm) for arm in ARMS}
        self.plan: ScenePlan = sample_scene(
            rng, self.task, self.agent, bases, self.held_out, self.rotate, self.acted
        )
        world.set_scene(list(self.plan.placements), self.plan.acted if self.task == "pour" else None)
        world.set_lighting(rng if self.lighting == "random" else None)
        world.set_ready()
        self.joints = np.concatenate([world.arm_joints(a) for a in ARMS])
        self.grips = np.full(2, GRIPPER_OPEN)
        for _ in range(SETTLE_STEPS):
            world.act(self.joints, self.grips)
        world.zero_wrench()
        self.description: Description = describe(self.task, self.plan.features, instruction_rng(seed))
        self.expert_rng = np.random.default_rng([seed, 1])
        self.steps = 0
        return self.observation()

    def expert_plan(self):
        """The scripted expert's (12 joints, 2 grips) per step for this scene, then a still end."""
        expert, plan = DescribeExpert(self.world, self.expert_rng), self.plan
        other = other_arm(plan.agent)
        motion = {
            "pick": lambda: expert.pick(plan.agent, plan.acted),
            "pour": lambda: expert.pour(plan.agent, plan.acted, plan.target, plan.amount),
            "exchange": lambda: expert.exchange(plan.agent, plan.acted),
            "open": lambda: expert.open(plan.agent),
            "twist": lambda: expert.twist(other),
        }[plan.task]
        joints = grips = None
        for joints, grips in motion():
            yield joints, grips
        for _ in range(END_STEPS):
            yield joints, grips

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (14,) or not np.isfinite(action).all():
            raise ValueError(
                "describe actions are 14 finite values (12 joints, left arm first, then 2 grippers), "
                f"got shape {action.shape}"
            )
        self.joints = action[:12]
        self.grips = gripper_command(action[12:])
        self.world.act(self.joints, self.grips)
        self.steps += 1
        return StepResult(self.observation(), 0.0, False, {})

    def executed_action(self, action: np.ndarray) -> np.ndarray:
        return executed_arm_action(action, joints=12)

    def outcome(self):
        return outcome(self.world, self.plan)

    def success(self) -> bool:
        return self.outcome().success

    def observation(self) -> dict[str, Any]:
        world = self.world
        readings = world.observe()
        names = [p.kind for p in self.plan.placements]
        poses = np.zeros((SLOTS + len(LIDS), 7))
        poses[: len(names)] = world.poses(names)
        for i, lid in enumerate(LIDS):
            if {"jar_lid": "jar", "saucepan_lid": "saucepan"}[lid] in names:
                poses[SLOTS + i] = world.poses([lid])[0]
        boxes = np.zeros((SLOTS, 5))
        for i, box in enumerate(world.image_boxes(IMAGE_SIZE)):
            boxes[i] = box
        obs: dict[str, Any] = {
            "observation.state": readings["joints"],
            "observation.joints": readings["joints"],
            "observation.tcp": readings["tcp"],
            "observation.wrench": readings["wrench"],
            "observation.tactile": readings["tactile"],
            "observation.environment_state": poses.reshape(-1),
            "annotation.objects": boxes.reshape(-1),
        }
        obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        obs["annotation.features"] = feature_codes(self.description.features)
        if self.render:
            obs["observation.images.overview"] = world.render("overview")
        obs["task"] = self.description.text
        return obs

    def close(self) -> None:
        self.world.close()


_ENVS: dict[str, DescribeEnv] = {}


def cached_env(objects: str = "known", **settings: Any) -> DescribeEnv:
    """A rendering env with the `objects` geometry, built once per process (building one costs
    seconds) and configured with `settings`. A reused env records what a fresh one would: `reset`
    restores the whole state."""
    if objects not in _ENVS:
        _ENVS[objects] = DescribeEnv(render=True, objects=objects)
        _ENVS[objects].world.images()  # creates the GL context, whose module registers EGL's exit hook,
        if len(_ENVS) == 1:  # so that this one, registered after it, runs before it
            atexit.register(_close_cached_envs)
    _ENVS[objects].configure(**settings)
    return _ENVS[objects]


def _close_cached_envs() -> None:
    while _ENVS:
        _ENVS.popitem()[1].close()


def record_demonstration(seed: int, options) -> Episode:
    """The expert's task on the scene `seed`, as a recorded episode."""
    env = cached_env(**env_settings(options))
    obs = env.reset(seed)
    frames = []
    for joints, grips in env.expert_plan():
        action = np.concatenate([joints, grips]).astype(np.float32)
        frames.append({**obs, "action": action})
        obs = env.step(action).observation
    frames.append({**obs, "action": frames[-1]["action"]})  # the post-action image is the last frame
    n = len(frames)
    for i, frame in enumerate(frames):
        frame["annotation.phase"] = np.array([i / (n - 1)], dtype=np.float32)
    result, plan = env.outcome(), env.plan
    metadata = {
        "seed": seed,
        "task": plan.task,
        "agent": plan.agent,
        "object": plan.acted,
        "target": plan.target,
        "amount": plan.amount,
        "features": dict(env.description.features),
        "template": env.description.template,
        "objects": [p.kind for p in plan.placements],
        "colours": [p.colour for p in plan.placements],
        "held_out": env.held_out,
        "options": {k: getattr(options, k) for k in ("lighting", "rotate", "objects")},
        "expert_success": result.success,
        "outcome": result.measures,
        "teaching_modality": "scripted",
    }
    return Episode(frames, metadata)
