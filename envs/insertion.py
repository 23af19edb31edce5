"""`insertion`: both arms carry a bracket with four grommets onto four pegs (bimanual insertion).

As in the research: the arms start holding the bracket lifted above the table (a predefined
grasp and lift, after which the F/T sensors are zeroed); demonstrations come from a space-mouse
operator (`teleop`) or a demonstrator guiding the bracket by hand (`kinesthetic`); the start pose
is fixed or varied within +-3 cm in x and y. Success: all four grommets down on their pegs and
both grippers open.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mmhub.language import describe
from mmhub.registry import SUITES
from mmhub.schema import Feature, SuiteSchema
from mmhub.suite import Episode, StepResult, Suite, SuiteEnv, flag_option

from .features import ARM_JOINTS, POSE, TACTILE, WRENCH, joint_features, tactile_feature
from .insertion_expert import EXPERTS
from .insertion_world import InsertionWorld, spring
from .world import ARMS

MODALITIES = tuple(EXPERTS)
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
)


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

    def reset(self, seed: int) -> dict[str, np.ndarray]:
        self.rng = self.world.start(seed)
        self._timers.clear()
        self.start_pose = self.world.bracket_pose()
        return observation(self.world, self.render)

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
        return StepResult(observation(self.world, self.render), float(done), done, {})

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


def _options(modality: str = "teleop", variation: bool | str = False) -> tuple[str, bool]:
    if modality not in MODALITIES:
        raise ValueError(f"unknown teaching modality {modality!r} for insertion; choose from {MODALITIES}")
    return modality, flag_option(variation, "variation")


@SUITES.register("insertion")
class InsertionSuite(Suite):
    name = "insertion"
    schema = SCHEMA
    max_steps = 600  # teleop demonstrations take about 210 steps, kinesthetic 110

    def make_env(self, render: bool = False, **options: Any) -> InsertionEnv:
        unknown = set(options) - {"variation"}
        if unknown:
            raise ValueError(f"insertion environments take only `variation`, got {sorted(unknown)}")
        _, variation = _options(variation=options.get("variation", False))
        return InsertionEnv(render=render, variation=variation)

    def record_episode(self, seed: int, **options: Any) -> Episode:
        unknown = set(options) - {"modality", "variation"}
        if unknown:
            raise ValueError(f"insertion takes options modality and variation, got {sorted(unknown)}")
        modality, variation = _options(**options)
        env = InsertionEnv(render=True, variation=variation)
        try:
            observations, actions, expert = run_demonstration(env, modality, seed)
            success = env.success()
            start_xy = env.start_pose[0][:2]
        finally:
            env.close()
        task = describe(TEMPLATES, env.rng)
        n = len(observations)
        frames = [
            {
                **o,
                "action": a,
                "annotation.phase": np.array([i / max(n - 1, 1)], dtype=np.float32),
                "task": task,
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
