"""The common policy interface every family implements (LeRobot-like names).

- a config dataclass per family, serialised to `config.json` and registered by name;
- `forward(batch) -> dict` with the training loss and its parts;
- `select_action(observation)` + `reset()` for families that act;
- `predict(observation, samples=N) -> Prediction` with mean and spread where supported;
- `save_pretrained(dir)` / `from_pretrained(dir)`: `config.json` + `model.safetensors` only, never
  pickle, so a downloaded checkpoint cannot run code. Normalization statistics are buffers of
  the model and travel inside `model.safetensors`.
"""

from __future__ import annotations

import dataclasses
import json
import os
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from mmhub.errors import CheckpointError
from mmhub.registry import POLICIES

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


@dataclass
class PolicyConfig:
    """Fields every family shares; families subclass it with their own hyper-parameters."""

    type: ClassVar[str] = ""
    input_features: list[str] = field(default_factory=lambda: ["observation.state"])
    output_features: list[str] = field(default_factory=lambda: ["action"])
    # filled from the dataset's features at training time, so the model is rebuilt from config alone
    feature_shapes: dict[str, list[int]] = field(default_factory=dict)
    seed: int = 0  # seeds initialisation, batching and dropout
    steps: int = 2000  # optimisation steps (gradient families)
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    eval_every: int = 200  # steps between validation passes and checkpoints
    closed_form: bool = False  # True for families trained by `fit` (BIP, ProMP)
    split: list[float] = field(default_factory=lambda: [0.8, 0.1, 0.1])  # train/val/test episodes
    pad_windows: bool = True  # False: only samples whose whole window lies inside one episode

    def windows(self) -> dict[str, list[int]]:
        """Frame offsets per feature that one training sample holds (0 = the current frame)."""
        return {key: [0] for key in self.input_features + self.output_features}

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, **dataclasses.asdict(self)}

    @classmethod
    def from_dict(cls, payload: dict[str, Any]) -> PolicyConfig:
        payload = dict(payload)
        payload.pop("type", None)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(payload) - known)
        if unknown:
            raise CheckpointError(f"{cls.__name__} has no fields {unknown}")
        return cls(**payload)

    def with_overrides(self, overrides: dict[str, str]) -> PolicyConfig:
        """A copy with `key=value` strings from the command line, parsed by each field's type."""
        fields = {f.name: f for f in dataclasses.fields(self)}
        parsed = {}
        for key, text in overrides.items():
            if key not in fields:
                raise ValueError(f"{self.type} config has no field {key!r}; it has {sorted(fields)}")
            current = getattr(self, key)
            try:
                value = json.loads(text) if not isinstance(current, str) else text
            except json.JSONDecodeError as error:
                raise ValueError(
                    f"{key}={text!r} is not valid JSON for a {type(current).__name__}"
                ) from error
            parsed[key] = value
        return dataclasses.replace(self, **parsed)


@dataclass
class Prediction:
    """What `predict` returns: a mean, its spread, and family-specific outputs."""

    mean: torch.Tensor | None = None
    std: torch.Tensor | None = None
    samples: torch.Tensor | None = None
    extras: dict[str, Any] = field(default_factory=dict)


def _as_batch(observation: dict[str, Any], keys: list[str]) -> dict[str, torch.Tensor]:
    """One observation (numpy or torch, unbatched) as a batch of one."""
    batch = {}
    for key in keys:
        if key not in observation:
            raise KeyError(f"observation lacks {key!r}; it has {sorted(observation)}")
        batch[key] = torch.as_tensor(np.asarray(observation[key]), dtype=torch.float32)[None]
    return batch


class Policy(nn.Module, ABC):
    """Base of every family. Subclasses set `name` and `config_class` and register themselves."""

    name: ClassVar[str]
    config_class: ClassVar[type[PolicyConfig]]

    def __init__(self, config: PolicyConfig, stats: dict[str, dict[str, np.ndarray]] | None = None):
        super().__init__()
        self.config = config

    @abstractmethod
    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        """Training losses; the key `loss` is what the optimiser minimises."""

    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        raise NotImplementedError(f"{self.name} does not act")

    def reset(self) -> None:  # noqa: B027 - stateless families have nothing to reset
        pass

    def predict(self, observation: dict[str, Any], samples: int = 1) -> Prediction:
        raise NotImplementedError(f"{self.name} does not predict")

    def fit(self, dataset) -> dict[str, float]:
        raise NotImplementedError(f"{self.name} is trained by gradient steps, not fit")

    def select_samples(self, dataset, split: str):
        """The samples of a split this family trains and is evaluated on (default: all of them)."""
        return dataset

    def evaluate_offline(self, dataset) -> dict[str, float] | None:
        """Family-specific offline metrics on held-out episodes; None means its training losses."""
        return None

    def report_offline(self, dataset, report, out: Path) -> None:  # noqa: B027 - most have no figures
        """Add family-specific tables and figures about held-out episodes to an evaluation report."""

    def observation_batch(self, observation: dict[str, Any]) -> dict[str, torch.Tensor]:
        return _as_batch(observation, self.config.input_features)

    # --- persistence -------------------------------------------------------------------------
    def save_pretrained(self, directory: str | Path) -> Path:
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        tensors = {k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}
        tmp_weights = directory / (WEIGHTS_NAME + ".tmp")
        save_file(tensors, str(tmp_weights), metadata={"family": self.name})
        tmp_config = directory / (CONFIG_NAME + ".tmp")
        tmp_config.write_text(json.dumps(self.config.to_dict(), indent=2, sort_keys=True))
        os.replace(tmp_config, directory / CONFIG_NAME)
        os.replace(tmp_weights, directory / WEIGHTS_NAME)
        return directory

    @classmethod
    def from_pretrained(cls, directory: str | Path) -> Policy:
        return load_policy(directory)


def load_config(directory: str | Path) -> PolicyConfig:
    path = Path(directory) / CONFIG_NAME
    if not path.exists():
        raise CheckpointError(f"{directory} holds no policy: {CONFIG_NAME} is missing")
    try:
        payload = json.loads(path.read_text())
    except json.JSONDecodeError as error:
        raise CheckpointError(f"{path} is not valid JSON: {error}") from error
    family = payload.get("type")
    if not family:
        raise CheckpointError(f"{path} does not say which policy family it is (no 'type')")
    return POLICIES.get(family).config_class.from_dict(payload)


def load_policy(directory: str | Path, overrides: dict[str, str] | None = None) -> Policy:
    """Rebuild a policy from `config.json` alone (with `overrides` of its fields, for this load
    only), then load `model.safetensors` into it."""
    directory = Path(directory)
    config = load_config(directory)
    if overrides:
        config = config.with_overrides(overrides)
    policy = POLICIES.get(config.type)(config)
    weights = directory / WEIGHTS_NAME
    if not weights.exists():
        raise CheckpointError(f"{directory} has a config but no {WEIGHTS_NAME}")
    try:
        state = load_file(str(weights))
    except (SafetensorError, OSError) as error:
        raise CheckpointError(f"{weights} is corrupt or truncated: {error}") from error
    try:
        policy.load_state_dict(state, strict=True)
    except RuntimeError as error:
        raise CheckpointError(f"{weights} does not fit its config.json: {error}") from error
    policy.eval()
    return policy
