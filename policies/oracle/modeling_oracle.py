"""A scripted policy for the tabletop suite that reads the answer off the annotations.

It is what a perfect perception and language module would hand the controller: the target's slot
(`annotation.target`), every slot's class (`annotation.objects`), the object poses
(`observation.environment_state`), how many balls have left each cup (the runtime key
`balls_left`: the expert's "a little" watches them) and the amount, read back from the
instruction's words. With
those it runs the suite's scripted expert (nominal style: no per-demonstration variation), so
`mmhub eval oracle --env tabletop` shows what the success predicates give a policy that does
everything right, through the same rollout path every acting family is judged by. A new plan
starts whenever the target changes (the sequence's switch from the cup to the bowl).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from mmhub.envs.common.features import ARMS
from mmhub.envs.tabletop.suite import SLOTS
from scipy.spatial.transform import Rotation

from mmhub.policy import Policy

from .configuration_oracle import OracleConfig


def _pose(vector: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Position and rotation matrix of an observed pose (xyz + quaternion wxyz)."""
    return vector[:3].copy(), Rotation.from_quat(vector[3:7], scalar_first=True).as_matrix()


class ObservedScene:
    """The part of `TabletopWorld`'s interface the expert plans with, answered from one observation
    (positions and poses) and a kinematic copy of the world (IK, the arm's base)."""

    def __init__(self, observation: dict[str, Any], kinematics) -> None:
        self.kinematics = kinematics
        self.acting = kinematics.acting
        self.ik = kinematics.ik
        self.state = np.asarray(observation["observation.state"], dtype=np.float64).reshape(-1)
        self.tcp = np.asarray(observation["observation.tcp"], dtype=np.float64).reshape(-1)
        poses = np.asarray(observation["observation.environment_state"], dtype=np.float64).reshape(SLOTS, 7)
        classes = np.asarray(observation["annotation.objects"]).reshape(SLOTS, 5)[:, 0].round().astype(int)
        from mmhub.envs.tabletop.objects import get_class

        self.slots = {
            get_class(int(c)).name: (get_class(int(c)), poses[i]) for i, c in enumerate(classes) if c
        }
        target = int(np.asarray(observation["annotation.target"]).reshape(-1)[0])
        self.target = get_class(int(classes[target]))
        self.names = [get_class(int(c)).name if c else None for c in classes]
        self.update(observation)

    def update(self, observation: dict[str, Any]) -> None:
        """Take the balls' state from a later observation: the expert's pour watches them."""
        self._balls_left = np.asarray(observation["balls_left"]).reshape(-1)

    def balls_left(self, name: str) -> int:
        return int(self._balls_left[self.names.index(name)])

    def arm_joints(self, arm: str) -> np.ndarray:
        return self.state[:6].copy()

    def base_xy(self, arm: str | None = None) -> np.ndarray:
        return self.kinematics.base_xy(arm)

    def object_position(self, name: str) -> np.ndarray:
        return self.slots[name][1][:3].copy()

    def object_pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        return _pose(self.slots[name][1])

    def tcp_pose(self, arm: str) -> tuple[np.ndarray, np.ndarray]:
        return _pose(self.tcp[7 * ARMS.index(arm) :])

    def held_cup(self):
        """The cup nearest the acting arm's tool (the one it holds, when it holds one)."""
        tool = self.tcp_pose(self.acting)[0]
        cups = [kind for kind, _ in self.slots.values() if kind.kind == "cup"]
        return min(cups, key=lambda kind: float(np.linalg.norm(self.object_position(kind.name) - tool)))


def acting_arm(observation: dict[str, Any]) -> str:
    """The arm whose joints `observation.state` carries."""
    state = np.asarray(observation["observation.state"]).reshape(-1)[:6]
    joints = np.asarray(observation["observation.joints"]).reshape(-1)
    return min(
        ARMS,
        key=lambda arm: float(np.abs(joints[6 * ARMS.index(arm) : 6 * ARMS.index(arm) + 6] - state).sum()),
    )


class OraclePolicy(Policy):
    """Tabletop oracle: the expert's pick or pour of the annotated target."""

    name = "oracle"
    config_class = OracleConfig
    scripted = True

    def __init__(self, config: OracleConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        self._kinematics: dict[str, Any] = {}  # per acting arm: a world without cameras, for IK
        self.reset()

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        raise NotImplementedError("the oracle is scripted: it has nothing to train")

    def reset(self) -> None:
        self._goal: str | None = None
        self._scene: ObservedScene | None = None
        self._plan: Iterator[tuple[np.ndarray, float]] | None = None
        self._last: np.ndarray | None = None

    def kinematics(self, arm: str):
        if arm not in self._kinematics:
            from mmhub.envs.tabletop.world import TabletopWorld

            self._kinematics[arm] = TabletopWorld(arm=arm, balls_per_cup=0)
        return self._kinematics[arm]

    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        from mmhub.envs.tabletop.expert import TabletopExpert
        from mmhub.envs.tabletop.language import amount_in

        scene = ObservedScene(observation, self.kinematics(acting_arm(observation)))
        if scene.target.name == self._goal:
            self._scene.update(observation)
        else:
            self._goal, self._scene = scene.target.name, scene
            expert = TabletopExpert(scene, rng=None)
            if scene.target.kind == "cup":
                self._plan = expert.pick(scene.target)
            else:
                amount = amount_in(str(observation.get("task", "")))
                if amount is None:
                    raise ValueError(f"the oracle cannot read an amount in {observation.get('task')!r}")
                self._plan = expert.pour(scene.held_cup(), scene.target, amount)
        step = next(self._plan, None)
        if step is not None:
            joints, grip = step
            self._last = np.concatenate([joints, [grip]]).astype(np.float32)
        elif self._last is None:
            raise RuntimeError("the oracle's plan is empty")
        return self._last.copy()
