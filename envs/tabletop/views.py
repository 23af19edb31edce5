"""Detector training views: many scenes, a few overview frames each, posed without physics.

The detector needs scene variety far more than motion: a demonstration costs about 15 s of physics
per scene for 300 near-identical frames. A view episode samples a scene like a demonstration does,
plans the expert's pick and pour of it, and poses the arm kinematically at a few steps of that
plan - the ready pose (the pick's first image), the pick's end (the pour's first image) and random
steps between - with the cup and its balls carried rigidly by the tool once the gripper has
closed. Only those frames are rendered, so a scene costs about a second. The frames are not a
trajectory (no physics ran between them; the fingers stay open and the balls stay in a tilted
cup), so these episodes are for the detector only; their metadata says `subtask: views`.
"""

from __future__ import annotations

import mujoco
import numpy as np

from mmhub.suite import Episode

from .expert import TabletopExpert
from .language import feature_label

# frames per scene: the pick's and the pour's first images and 22 random plan steps. The recorder's
# per-episode transaction costs about 3 s whatever the length, so fewer frames do not buy more scenes
VIEW_FRAMES = 24


class CarriedCup:
    """Moves a cup and its balls rigidly with the acting arm's tool, from the pose they had at grasp."""

    def __init__(self, world, cup: str) -> None:
        self.world, self.cup = world, cup
        tool_pos, tool_mat = world.tcp_pose(world.acting)
        qpos = world.mj_data.qpos
        self.addresses = [world.free_qpos[cup][0]] + [
            address for owner, (address, _) in world.ball_qpos if owner == cup
        ]
        self.resting = qpos.copy()  # where the cup and its balls stood before the grasp
        self.local = []  # each body's (position, rotation) in the tool frame
        for address in self.addresses:
            mat = np.empty(9)
            mujoco.mju_quat2Mat(mat, qpos[address + 3 : address + 7])
            self.local.append(
                (tool_mat.T @ (qpos[address : address + 3] - tool_pos), tool_mat.T @ mat.reshape(3, 3))
            )

    def put_back(self) -> None:
        qpos = self.world.mj_data.qpos
        for address in self.addresses:
            qpos[address : address + 7] = self.resting[address : address + 7]
        pose(self.world)

    def follow(self) -> None:
        tool_pos, tool_mat = self.world.tcp_pose(self.world.acting)
        qpos = self.world.mj_data.qpos
        for address, (pos, mat) in zip(self.addresses, self.local, strict=True):
            quat = np.empty(4)
            mujoco.mju_mat2Quat(quat, (tool_mat @ mat).reshape(-1))
            qpos[address : address + 3] = tool_pos + tool_mat @ pos
            qpos[address + 3 : address + 7] = quat
        pose(self.world)


def pose(world, joints: np.ndarray | None = None) -> None:
    """Set the acting arm's joints (if given) and update only what the camera and the labels read:
    positions and cameras (`mj_forward` would also run collision detection, 28 ms here)."""
    if joints is not None:
        world.mj_data.qpos[world.arm[world.acting]._ref_joint_pos_indexes] = joints
    mujoco.mj_kinematics(world.mj_model, world.mj_data)
    mujoco.mj_camlight(world.mj_model, world.mj_data)


def record_views(seed: int, options) -> Episode:
    """`VIEW_FRAMES` kinematically posed, rendered frames of scene `seed` along the expert's plan."""
    from .env import cached_env

    return Episode(*_views(cached_env(**{**options.to_dict("env"), "subtask": "pick"}), seed))


def _views(env, seed: int) -> tuple[list[dict], dict]:
    from .env import scene_metadata

    env.reset(seed)
    world, plan = env.world, env.plan
    expert = TabletopExpert(world, env.expert_rng)
    pick = list(expert.pick(plan.cup))
    close = next(i for i, (_, grip) in enumerate(pick) if grip > 0)
    pose(world, pick[close][0])
    carried = CarriedCup(world, plan.cup.name)
    pose(world, pick[-1][0])
    carried.follow()
    pour = list(expert.pour(plan.cup, plan.bowl, plan.amount))  # plans from where the pick ended
    steps = [*pick, *pour]
    rng = np.random.default_rng([seed, 2])
    between = [i for i in range(1, len(steps)) if i != len(pick)]
    chosen = sorted([0, len(pick), *rng.choice(between, VIEW_FRAMES - 2, replace=False).tolist()])
    frames = []
    for n, index in enumerate(chosen):
        joints, grip = steps[index]
        pose(world, joints)
        carried.follow() if index >= close else carried.put_back()
        env.phase = "pick" if index < len(pick) else "pour"
        frame = env.observation()
        frame["action"] = np.concatenate([joints, [grip]]).astype(np.float32)
        frame["annotation.phase"] = np.array([n / (len(chosen) - 1)], dtype=np.float32)
        frames.append(frame)
    metadata = {
        **scene_metadata(env, seed),
        "subtask": "views",
        "target": plan.cup.name,
        "target_class": plan.cup.class_id,
        "amount": plan.amount,
        "features": feature_label(env.instructions["pour"].features),
        "template": env.instructions["pick"].template,
        "expert_success": None,
        "delivered_fraction": None,
        "fraction_in_target": None,
    }
    return frames, metadata
