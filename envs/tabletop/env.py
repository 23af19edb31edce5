"""The tabletop environment (one sub-task per episode) and the recorded demonstration."""

from __future__ import annotations

import atexit
from typing import Any

import numpy as np
from mmhub.envs.common.features import ARMS, TACTILE, other_arm
from mmhub.envs.common.world import GRIPPER_CLOSED, GRIPPER_OPEN, executed_arm_action, gripper_command

from mmhub.language import instruction_rng
from mmhub.suite import Episode, StepResult, SuiteEnv

from .expert import TabletopExpert, ready_joints
from .language import Instruction, feature_label, pick_instruction, pour_instruction
from .objects import ScenePlan, sample_scene
from .scene import BALL_RADIUS, NUM_BALLS
from .success import EpisodeEvents, PourOutcome, pick_success, pour_outcome
from .suite import IMAGE_SIZE, SLOTS
from .world import Placement, TabletopWorld

PICK_DONE_STEPS = 3  # a pick ends once the target has been held and lifted this many steps
# A pour starts where the expert's pick of its scene ends. When that pick's grasp slips (about 1 in
# 40 scenes), the pick is redrawn with the next style draws, so a pour is never judged from a cup
# on the table; the pick episode keeps its own (failed) draw.
PICK_DRAWS = 3
POUR_TILTED_DEG, POUR_UPRIGHT_DEG = 60.0, 20.0  # a pour ends when the cup has tilted and is back up


class TabletopEnv(SuiteEnv):
    """A pick, a pour, or the sequence (the pick, then the pour from where it ended, the instruction
    switching to the pour's once the pick is done). The action is the acting arm's 6 joint targets
    and its gripper command."""

    def __init__(
        self,
        render: bool = False,
        subtask: str = "pick",
        arm: str = "left",
        lighting: str = "default",
        words: str = "train",
        balls_per_cup: int = NUM_BALLS,
        freeze_unused: bool = True,
        ball_radius: float = BALL_RADIUS,
    ) -> None:
        self.render, self.subtask, self.lighting, self.words = render, subtask, lighting, words
        cameras = {"overview": IMAGE_SIZE} if render else None
        self.world = TabletopWorld(
            arm=arm,
            cameras=cameras,
            balls_per_cup=balls_per_cup,
            freeze_unused=freeze_unused,
            ball_radius=ball_radius,
        )
        self.other = other_arm(arm)

    # --- reset --------------------------------------------------------------------------------
    def reset(self, seed: int) -> dict[str, Any]:
        for attempt in range(PICK_DRAWS):  # a pour starts from a cup the expert's pick holds
            observation = self._reset(seed, attempt)
            if self.subtask != "pour" or self._held_and_lifted():
                break
        return observation

    def _reset(self, seed: int, attempt: int) -> dict[str, Any]:
        world = self.world
        rng = world.start(seed)
        world.park_other_arm()
        self.plan: ScenePlan = sample_scene(rng, world.base_xy(), np.zeros(2))
        world.set_scene([Placement(k, xy, yaw) for k, xy, yaw in self.plan.objects])
        world.set_lighting(rng if self.lighting == "random" else None)
        self.parked = world.arm_joints(self.other)
        self.joints = self.ready_joints()
        world.set_arm_joints(world.acting, self.joints)
        for _ in range(3):
            self._act(self.joints, GRIPPER_OPEN)
        world.zero_wrench()
        words = instruction_rng(seed)  # the pick's sentence first, then the pour's: both episodes agree
        kinds = world.kinds()
        self.instructions = {
            "pick": pick_instruction(self.plan.cup, kinds, words, self.words),
            "pour": pour_instruction(self.plan.bowl, self.plan.amount, kinds, words, self.words),
        }
        self.expert_rng = np.random.default_rng([seed, 1] if attempt == 0 else [seed, 1, attempt])
        if self.subtask == "pour":  # start where the expert's pick ends
            expert = TabletopExpert(world, self.expert_rng)
            for joints, grip in expert.pick(self.plan.cup):
                self._act(joints, grip)
            self.joints = expert.joints
        self.events = EpisodeEvents(ball_left=np.zeros(len(world.balls(self.plan.cup.name)), dtype=bool))
        self.steps, self._done_count, self._closed = 0, 0, self.subtask == "pour"
        self.phase = "pour" if self.subtask == "pour" else "pick"
        self.pick_ok: bool | None = None  # the sequence's pick, scored when it ends
        return self.observation()

    def ready_joints(self) -> np.ndarray:
        return ready_joints(self.world, self.world.acting)

    @property
    def instruction(self) -> Instruction:
        return self.instructions[self.phase]

    @property
    def target(self) -> str:
        return (self.plan.cup if self.phase == "pick" else self.plan.bowl).name

    # --- stepping -----------------------------------------------------------------------------
    def _act(self, joints: np.ndarray, grip: float) -> None:
        world = self.world
        arms = {world.acting: (np.asarray(joints, float), grip), self.other: (self.parked, GRIPPER_OPEN)}
        world.act(np.concatenate([arms[a][0] for a in ARMS]), np.array([arms[a][1] for a in ARMS]))

    def step(self, action: np.ndarray) -> StepResult:
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (7,) or not np.isfinite(action).all():
            raise ValueError(
                f"tabletop action must be 7 finite values (6 joints, gripper), got shape {action.shape}"
            )
        grip = float(gripper_command(action[6]))
        if grip == GRIPPER_CLOSED and not self._closed:
            self._closed = True
            tcp = self.world.tcp_pose(self.world.acting)[0]
            self.events.nearest_at_close = self.world.nearest_object(tcp)
            self.events.target_distance = float(
                np.linalg.norm(tcp - self.world.object_position(self.plan.cup.name))
            )
        self._act(action[:6], grip)
        self.steps += 1
        self._track_pour()
        done = self._finished()
        if done and self.subtask == "sequence" and self.phase == "pick":
            self.pick_ok, self.phase, done = self._pick_success(), "pour", False
            self.events.target_distance = None  # the sequence reports its pour's
        return StepResult(self.observation(), float(done and self.success()), done, self.info())

    def executed_action(self, action: np.ndarray) -> np.ndarray:
        return executed_arm_action(action, joints=6)

    def _track_pour(self) -> None:
        cup = self.plan.cup.name
        axis = self.world.object_pose(cup)[1][:, 2]
        self.events.max_tilt_deg = max(
            self.events.max_tilt_deg, float(np.degrees(np.arccos(np.clip(axis[2], -1, 1))))
        )
        left = ~self.world.balls_in_cup(cup)
        if left.any() and not self.events.ball_left.any():  # the first drop
            first = self.world.balls(cup)[np.flatnonzero(left)[0]]
            self.events.first_drop_bowl = self.world.nearest_object(first, kind="bowl")
            tcp = self.world.tcp_pose(self.world.acting)[0]
            bowl = self.world.object_position(self.plan.bowl.name)
            self.events.target_distance = float(np.linalg.norm((tcp - bowl)[:2]))
        self.events.ball_left |= left

    def _held_and_lifted(self) -> bool:
        cup = self.plan.cup.name
        return self.world.cup_held(cup) and self.world.cup_lifted(cup, 0.1)

    def _finished(self) -> bool:
        cup = self.plan.cup.name
        if self.phase == "pick":
            self._done_count = self._done_count + 1 if self._held_and_lifted() else 0
            return self._done_count >= PICK_DONE_STEPS
        axis = self.world.object_pose(cup)[1][:, 2]
        upright = np.degrees(np.arccos(np.clip(axis[2], -1, 1))) < POUR_UPRIGHT_DEG
        return bool(self.events.max_tilt_deg > POUR_TILTED_DEG and upright)

    # --- outcome --------------------------------------------------------------------------------
    def pour_result(self) -> PourOutcome:
        cup = self.plan.cup.name
        left = self.events.ball_left & ~self.world.balls_in_cup(cup)
        return pour_outcome(
            self.plan.bowl.name, left, self.world.bowls_holding(self.world.balls(cup)), self.events
        )

    def _pick_success(self) -> bool:
        cup = self.plan.cup.name
        return pick_success(cup, self.world.cup_held(cup), self.world.cup_lifted(cup), self.events)

    def success(self) -> bool:
        if self.subtask == "pick":
            return self._pick_success()
        if self.subtask == "sequence" and not self.pick_ok:
            return False  # the pick failed or never ended
        return self.pour_result().success

    def info(self) -> dict[str, Any]:
        info: dict[str, Any] = {
            "subtask": self.subtask,
            "phase": self.phase,
            "cup": self.plan.cup.name,
            "target": self.target,
            "features": feature_label(self.instruction.features),
            "nearest_at_close": self.events.nearest_at_close,
            "target_distance": self.events.target_distance,
        }
        if self.subtask == "sequence":
            info["pick_success"] = bool(self.pick_ok)
        if self.phase == "pour":
            outcome = self.pour_result()
            info.update(
                amount=self.plan.amount,
                delivered_fraction=outcome.delivered_fraction,
                fraction_in_target=outcome.fraction_in_target,
                amount_delivered=outcome.amount_delivered,
                first_drop_bowl=outcome.first_drop_bowl,
            )
        return info

    # --- observations ---------------------------------------------------------------------------
    def observation(self) -> dict[str, Any]:
        world = self.world
        readings = world.observe()
        arm = ARMS.index(world.acting)
        state = np.concatenate(
            [readings["joints"][6 * arm : 6 * arm + 6], readings["joints"][12 + arm : 13 + arm]]
        )
        poses = np.zeros((SLOTS, 7))
        for i, (_, pose) in enumerate(world.object_poses()):
            poses[i] = pose
        objects = np.zeros((SLOTS, 5))
        for i, box in enumerate(world.image_boxes(IMAGE_SIZE)):
            objects[i] = box
        obs: dict[str, Any] = {
            "observation.state": state,
            "observation.joints": readings["joints"],
            "observation.tcp": readings["tcp"],
            "observation.wrench": readings["wrench"],
            "observation.tactile": readings["tactile"][58 * arm : 58 * arm + len(TACTILE)],
            "observation.environment_state": poses.reshape(-1),
            "annotation.objects": objects.reshape(-1),
        }
        obs = {k: np.asarray(v, dtype=np.float32) for k, v in obs.items()}
        kinds = [p.kind for p in world.placements]
        obs["annotation.target"] = np.array([[k.name for k in kinds].index(self.target)], np.int64)
        obs["balls_left"] = np.zeros(SLOTS, np.int64)
        for i, kind in enumerate(kinds):
            obs["balls_left"][i] = world.balls_left(kind.name) if kind.kind == "cup" else 0
        if self.render:
            obs["observation.images.overview"] = world.render("overview")
        obs["task"] = self.instruction.text
        return obs

    def close(self) -> None:
        self.world.close()


def run_expert(env: TabletopEnv, seed: int, turn_deg: float | None = None) -> tuple[list, list]:
    """Reset `env` on scene `seed` and let the expert do its sub-task: the (observations, actions).
    `turn_deg`: a pour at that fixed wrist turn (`TabletopExpert.pour`)."""
    obs = env.reset(seed)
    expert = TabletopExpert(env.world, env.expert_rng)
    if env.subtask == "pour":
        expert.joints = env.joints
        plan = expert.pour(env.plan.cup, env.plan.bowl, env.plan.amount, turn_deg)
    else:
        plan = expert.pick(env.plan.cup)
    observations, actions = [], []
    for joints, grip in plan:
        action = np.concatenate([joints, [grip]]).astype(np.float32)
        observations.append(obs)
        actions.append(action)
        obs = env.step(action).observation
    return observations, actions


_ENVS: dict[tuple, TabletopEnv] = {}


def cached_env(subtask: str, **settings: Any) -> TabletopEnv:
    """A rendering env for `settings`, built once per process (building one costs 3 s) and set to
    `subtask`. A reused env records what a fresh one would: `reset` restores the whole state."""
    key = tuple(sorted(settings.items()))
    if key not in _ENVS:
        _ENVS[key] = TabletopEnv(render=True, **settings)
        _ENVS[key].world.images()  # creates the GL context, whose module registers EGL's exit hook,
        if len(_ENVS) == 1:  # so that this one, registered after it, runs before it
            atexit.register(_close_cached_envs)
    _ENVS[key].subtask = subtask
    return _ENVS[key]


def _close_cached_envs() -> None:
    while _ENVS:
        _ENVS.popitem()[1].close()


def record_demonstration(seed: int, options) -> Episode:
    """The expert's pick or pour of the scene `seed`, as a recorded episode."""
    env = cached_env(**options.to_dict("env"))
    observations, actions = run_expert(env, seed)
    success, info = env.success(), env.info()
    n = len(observations)
    frames = [
        {**o, "action": a, "annotation.phase": np.array([i / max(n - 1, 1)], dtype=np.float32)}
        for i, (o, a) in enumerate(zip(observations, actions, strict=True))
    ]
    metadata = {
        **scene_metadata(env, seed),
        "subtask": env.subtask,
        "target": env.target,
        "target_class": next(p.kind.class_id for p in env.world.placements if p.kind.name == env.target),
        "amount": env.plan.amount if env.subtask == "pour" else None,
        "features": feature_label(env.instruction.features),
        "template": env.instruction.template,
        "expert_success": bool(success),
        "delivered_fraction": info.get("delivered_fraction"),
        "fraction_in_target": info.get("fraction_in_target"),
    }
    return Episode(frames, metadata)


def scene_metadata(env: TabletopEnv, seed: int) -> dict[str, Any]:
    """The episode metadata every recording of scene `seed` shares, whatever its sub-task."""
    return {
        "seed": seed,
        "scene_seed": seed,
        "cup": env.plan.cup.name,
        "objects": [p.kind.name for p in env.world.placements],
        "words": env.words,
        "lighting": env.lighting,
        "arm": env.world.acting,
        "teaching_modality": "scripted",
    }
