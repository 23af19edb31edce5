"""A policy trained by LeRobot's own `lerobot-train`, behind mmhub's `Policy` interface, so
`mmhub eval` rolls it out in a suite like any family (e.g. ACT as a baseline that cannot read the
instruction).

LeRobot does the work with its own classes: `PreTrainedConfig` and the policy class rebuild the
model from `pretrained_model/`, and its saved pre/post-processors normalize the observation and
unnormalize the action exactly as in training. This module only turns mmhub's observation (numpy,
HxWx3 uint8 images, unbatched) into LeRobot's batch (float CHW images in [0, 1], a batch of one).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mmhub.errors import CheckpointError, ConfigError
from mmhub.policy import Policy, PolicyConfig

PREPROCESSOR_CONFIG = "policy_preprocessor.json"  # = lerobot POLICY_PREPROCESSOR_DEFAULT_NAME + ".json"


def lerobot_pretrained_dir(directory: str | Path) -> Path | None:
    """The LeRobot `pretrained_model` folder that `directory` is or holds: the folder itself, a
    checkpoint step (`<step>/pretrained_model`) or a lerobot-train output folder (its
    `checkpoints/last`); None when it is none of them (checks files only, imports nothing)."""
    directory = Path(directory)
    for candidate in (
        directory,
        directory / "pretrained_model",
        directory / "checkpoints/last/pretrained_model",
    ):
        if (candidate / PREPROCESSOR_CONFIG).is_file() and (candidate / "config.json").is_file():
            return candidate
    return None


class LeRobotPolicy(Policy):
    """A LeRobot pretrained policy: `select_action` runs its preprocessor, `select_action` and
    postprocessor on one mmhub observation; `reset` empties its action queue between episodes."""

    config_class = PolicyConfig

    def __init__(self, pretrained: str | Path, overrides: dict[str, str] | None = None):
        # imported here: loading an mmhub policy must not import every LeRobot policy
        from draccus.utils import DraccusException
        from lerobot.configs.policies import PreTrainedConfig
        from lerobot.configs.types import FeatureType
        from lerobot.policies.factory import get_policy_class, make_pre_post_processors

        pretrained = Path(pretrained)
        lerobot_config = PreTrainedConfig.from_pretrained(pretrained)
        if overrides:  # `--set KEY=VALUE`: a field of LeRobot's config (e.g. n_action_steps), this load only
            fields = sorted(f.name for f in dataclasses.fields(lerobot_config))
            unknown = sorted(set(overrides) - set(fields))
            if unknown:  # checked here: draccus would print its usage and exit
                raise ConfigError(
                    f"LeRobot {lerobot_config.type} config has no field {unknown}; it has {fields}"
                )
            cli_overrides = [f"--{key}={value}" for key, value in overrides.items()]
            try:
                lerobot_config = PreTrainedConfig.from_pretrained(pretrained, cli_overrides=cli_overrides)
            except (DraccusException, ValueError) as error:
                raise ConfigError(f"--set {' '.join(cli_overrides)}: {error}") from None
        super().__init__(PolicyConfig(input_features=list(lerobot_config.input_features)))
        self.lerobot_config = lerobot_config
        self.visual = [k for k, f in lerobot_config.input_features.items() if f.type is FeatureType.VISUAL]
        self.name = f"lerobot-{lerobot_config.type}"  # e.g. lerobot-act in reports
        try:
            self.lerobot = get_policy_class(lerobot_config.type).from_pretrained(
                pretrained, config=lerobot_config
            )
        except (OSError, RuntimeError) as error:
            raise CheckpointError(
                f"{pretrained} does not load as a LeRobot {lerobot_config.type}: {error}"
            ) from error
        self.preprocessor, self.postprocessor = make_pre_post_processors(
            lerobot_config,
            pretrained_path=str(pretrained),
            preprocessor_overrides={"device_processor": {"device": str(lerobot_config.device)}},
        )

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        raise NotImplementedError(f"{self.name} trains with lerobot-train, not mmhub")

    def evaluate_offline(self, dataset) -> dict[str, float] | None:
        raise ValueError(f"{self.name} is evaluated closed-loop only (--env); lerobot-train logs its loss")

    def save_pretrained(self, directory: str | Path) -> Path:
        # an mmhub config.json would not rebuild it: hand its LeRobot folder around instead
        raise NotImplementedError(f"{self.name} is saved by lerobot-train; pass its pretrained_model folder")

    def reset(self) -> None:
        self.lerobot.reset()
        self.preprocessor.reset()
        self.postprocessor.reset()

    def observation_batch(self, observation: dict[str, Any]) -> dict[str, Any]:
        """One mmhub observation as LeRobot's batch of one: images float CHW in [0, 1], the rest
        float32, each with a batch dimension, and the instruction as `task`."""
        batch: dict[str, Any] = {}
        for key, feature in self.lerobot_config.input_features.items():
            if key not in observation:
                raise KeyError(f"{self.name} reads {key!r}; the observation has {sorted(observation)}")
            value = torch.as_tensor(np.asarray(observation[key]))
            # HxWx3 uint8 -> 3xHxW float in [0, 1], as LeRobot's dataset hands images to training
            value = value.permute(2, 0, 1).float() / 255 if key in self.visual else value.float()
            if tuple(value.shape) != tuple(feature.shape):
                raise ValueError(
                    f"{key} has shape {tuple(value.shape)}; {self.name} was trained on {feature.shape}"
                )
            batch[key] = value[None]
        batch["task"] = [observation.get("task", "")]
        return batch

    @torch.no_grad()
    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        batch = self.preprocessor(self.observation_batch(observation))
        action = self.postprocessor(self.lerobot.select_action(batch))
        return action[0].numpy()
