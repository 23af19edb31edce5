"""The common policy interface every family implements (LeRobot-like names).

- a config dataclass per family, serialised to `config.json` and registered by name; every value
  is checked against its field's type and range when a config is built (code, `--set`, a loaded
  `config.json`), so a bad value is refused before anything runs;
- `forward(batch) -> dict` with the training loss and its parts;
- `select_action(observation)` + `reset()` for families that act;
- `predict(observation, samples=N) -> Prediction` with mean and spread where supported;
- `save_pretrained(dir)` / `from_pretrained(dir)`: `config.json` + `model.safetensors` only, never
  pickle, so a downloaded checkpoint cannot run code. Normalization statistics are buffers of
  the model and travel inside `model.safetensors`.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import os
import types
import typing
from abc import ABC, abstractmethod
from collections.abc import Callable, Mapping
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from mmhub.errors import CheckpointError, ConfigError
from mmhub.registry import POLICIES

CONFIG_NAME = "config.json"
WEIGHTS_NAME = "model.safetensors"


def one_of(choices: tuple[str, ...]) -> Callable[[Any], str | None]:
    """A `config_field` check: the value is one of `choices`."""
    return lambda value: None if value in choices else f"must be one of {', '.join(choices)}, got {value!r}"


def config_field(
    default: Any = MISSING,
    *,
    factory: Callable[[], Any] | None = None,
    minimum: float | None = None,
    above: float | None = None,
    check: Callable[[Any], str | None] | None = None,
    resumable: bool = False,
    absent: Any = MISSING,
) -> Any:
    """A config field with its range: `minimum` (value >= it), `above` (value > it), or `check`
    (returns what is wrong, or None). `resumable` fields may change when a run is resumed
    (`train --resume --set`). `absent`: the value a config.json written before the field existed
    stands for, where that is not the default (what its run was trained with). A family that
    redeclares the field with a new default keeps its range."""
    metadata = {"minimum": minimum, "above": above, "check": check, "resumable": resumable, "absent": absent}
    return field(default=default, default_factory=factory or MISSING, metadata=metadata)


def _fractions(value: list[float]) -> str | None:
    if len(value) != 3 or any(not 0 <= v <= 1 for v in value) or abs(sum(value) - 1) > 1e-6:
        return f"must be three fractions in [0, 1] (train, val, test) that sum to 1, got {value!r}"
    return None


def _not_empty(value: list) -> str | None:
    return None if value else "must name at least one feature"


LR_SCHEDULES = ("constant", "cosine")  # cosine: from lr down to 0 at `steps`


@dataclass
class PolicyConfig:
    """Fields every family shares; families subclass it with their own hyper-parameters (a
    subclass that defines `__post_init__` calls this one's, which checks every field)."""

    type: ClassVar[str] = ""
    # per suite, the `--set` values a new run on that suite's datasets starts from (a family whose
    # inputs differ by suite, e.g. the reward model's channels); the command line's --set wins
    suite_defaults: ClassVar[dict[str, dict[str, str]]] = {}
    input_features: list[str] = config_field(factory=lambda: ["observation.state"], check=_not_empty)
    output_features: list[str] = config_field(factory=lambda: ["action"], check=_not_empty)
    # filled from the dataset's features at training time, so the model is rebuilt from config alone
    feature_shapes: dict[str, list[int]] = field(default_factory=dict)
    seed: int = config_field(0, minimum=0)  # seeds initialisation, batching and dropout
    steps: int = config_field(2000, minimum=1, resumable=True)  # optimisation steps (gradient families)
    batch_size: int = config_field(256, minimum=1)
    lr: float = config_field(1e-3, above=0)
    lr_schedule: str = config_field("constant", check=one_of(LR_SCHEDULES))
    weight_decay: float = config_field(0.0, minimum=0)
    # steps between validation passes and checkpoints
    eval_every: int = config_field(200, minimum=1, resumable=True)
    closed_form: bool = False  # True for families trained by `fit` (BIP, ProMP)
    # train/val/test episodes
    split: list[float] = config_field(factory=lambda: [0.8, 0.1, 0.1], check=_fractions)
    pad_windows: bool = True  # False: only samples whose whole window lies inside one episode

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, checked_value(type(self), f.name, getattr(self, f.name)))

    def windows(self) -> dict[str, list[int]]:
        """Frame offsets per feature that one training sample holds (0 = the current frame)."""
        return {key: [0] for key in self.input_features + self.output_features}

    def to_dict(self) -> dict[str, Any]:
        return {"type": self.type, **dataclasses.asdict(self)}

    @classmethod
    def resumable_fields(cls) -> list[str]:
        """Fields a resumed run may change (`config_field(resumable=True)`)."""
        return [f.name for f in dataclasses.fields(cls) if _field_spec(cls, f.name).get("resumable")]

    @classmethod
    def from_dict(cls, payload: dict[str, Any]) -> PolicyConfig:
        payload = dict(payload)
        payload.pop("type", None)
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(payload) - known)
        if unknown:
            raise CheckpointError(f"{cls.__name__} has no fields {unknown}")
        for name in known - set(payload):
            absent = _field_spec(cls, name).get("absent", MISSING)
            if absent is not MISSING:
                payload[name] = absent
        return cls(**payload)

    def with_overrides(self, overrides: dict[str, str]) -> PolicyConfig:
        """A copy with `key=value` strings from the command line, parsed as JSON (text for a str
        field) and checked against each field's type and range."""
        fields = {f.name for f in dataclasses.fields(self)}
        parsed = {}
        for key, text in overrides.items():
            if key not in fields:
                raise ConfigError(f"{self.type} config has no field {key!r}; it has {sorted(fields)}")
            try:
                parsed[key] = checked_value(type(self), key, _parse(text, _hints(type(self))[key]))
            except ConfigError as error:
                raise ConfigError(f"--set {key}={text!r}: {error}") from None
        return dataclasses.replace(self, **parsed)


@functools.cache
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _field_spec(cls: type, name: str) -> Mapping[str, Any]:
    """The range of field `name`: from the nearest class that declared one (a subclass that only
    changes a default keeps its base's range)."""
    for klass in cls.__mro__:
        declared = getattr(klass, "__dataclass_fields__", {}).get(name)
        if declared is not None and declared.metadata:
            return declared.metadata
    return {}


def _parse(text: str, kind: Any) -> Any:
    """Command-line text for a field of type `kind`: JSON, except for a text field."""
    union = typing.get_origin(kind) in (typing.Union, types.UnionType)
    if kind is str or (union and str in typing.get_args(kind)):
        return text
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text  # not JSON: the type check below says what was expected


def checked_value(cls: type, name: str, value: Any) -> Any:
    """`value` as field `name` of config class `cls` holds it (ints widened to float fields), or a
    ConfigError saying which type or range it misses."""
    value = _typed(value, _hints(cls)[name], name)
    spec = _field_spec(cls, name)
    if spec.get("minimum") is not None and value < spec["minimum"]:
        raise ConfigError(f"{name} must be at least {spec['minimum']}, got {value!r}")
    if spec.get("above") is not None and value <= spec["above"]:
        raise ConfigError(f"{name} must be above {spec['above']}, got {value!r}")
    problem = spec["check"](value) if spec.get("check") else None
    if problem:
        raise ConfigError(f"{name} {problem}")
    return value


def _typed(value: Any, kind: Any, name: str) -> Any:
    origin, args = typing.get_origin(kind), typing.get_args(kind)
    if origin in (typing.Union, types.UnionType):
        if value is None and type(None) in args:
            return None
        errors = []
        for option in (a for a in args if a is not type(None)):
            try:
                return _typed(value, option, name)
            except ConfigError as error:
                errors.append(str(error))
        raise ConfigError(" or ".join(errors))
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name} must be true or false, got {value!r}")
        return value
    if kind is int:
        if isinstance(value, bool) or not isinstance(value, int | float) or not float(value).is_integer():
            raise ConfigError(f"{name} must be an integer, got {value!r}")
        return int(value)
    if kind is float:
        if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
            raise ConfigError(f"{name} must be a finite number, got {value!r}")
        return float(value)
    if kind is str:
        if not isinstance(value, str):
            raise ConfigError(f"{name} must be a string, got {value!r}")
        return value
    if kind is list or origin is list:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{name} must be a list, got {value!r}")
        item = args[0] if args else Any
        return [_typed(v, item, f"{name}[{i}]") for i, v in enumerate(value)]
    if kind is dict or origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"{name} must be a JSON object, got {value!r}")
        key_kind, value_kind = args if args else (Any, Any)
        return {
            _typed(k, key_kind, f"a key of {name}"): _typed(v, value_kind, f"{name}[{k!r}]")
            for k, v in value.items()
        }
    return value  # Any, or a type this check does not know: taken as it is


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
    scripted: ClassVar[bool] = False  # True: no weights; `load_policy(name)` builds it by its name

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

    @classmethod
    def complete_config(cls, config: PolicyConfig, table, train_episodes: list[int]) -> PolicyConfig:
        """A new run's config completed from its training episodes before the model is built (the
        captioner's vocabulary); the default keeps it as it is."""
        return config

    def select_samples(self, dataset, split: str):
        """The samples of a split this family trains and is evaluated on (default: all of them)."""
        return dataset

    def evaluate_offline(self, dataset) -> dict[str, float] | None:
        """Family-specific offline metrics on held-out episodes; None means its training losses."""
        return None

    def report_offline(self, dataset, report, out: Path) -> None:  # noqa: B027 - most have no figures
        """Add family-specific tables and figures about held-out episodes to an evaluation report."""

    @classmethod
    def tunes(cls, config: PolicyConfig) -> bool:
        """Whether `tune` searches anything for a run of `config` (the default searches nothing)."""
        return False

    @classmethod
    def tune_fields(cls) -> tuple[str, ...]:
        """The config fields `tune`'s search depends on: a run whose values of them changed since
        its search (`train --resume --set` of new candidates, an old run after a new field) searches
        its trained policy again."""
        return ()

    @classmethod
    def tune_settings(cls, config: PolicyConfig) -> dict[str, Any]:
        return {k: getattr(config, k) for k in cls.tune_fields()}

    def tune(self, run: Path, train_episodes: list[dict], progress: bool = True) -> None:  # noqa: B027
        """After training: settings chosen by trying the trained policy out (the DPM's controller),
        written into the run. `train_episodes` is the training split's episode metadata."""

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
    family = payload.get("type") if isinstance(payload, dict) else None
    if not family:
        raise CheckpointError(f"{path} does not say which policy family it is (no 'type')")
    try:
        return POLICIES.get(family).config_class.from_dict(payload)
    except ConfigError as error:
        raise CheckpointError(f"{path}: {error}") from error


def load_policy(directory: str | Path, overrides: dict[str, str] | None = None) -> Policy:
    """Rebuild a policy from `config.json` alone (with `overrides` of its fields, for this load
    only), then load `model.safetensors` into it. A LeRobot `pretrained_model` folder (or a
    lerobot-train output folder) loads as a `LeRobotPolicy`, with `overrides` of LeRobot's config."""
    directory = Path(directory)
    if not directory.exists() and str(directory) in POLICIES.names():
        family = POLICIES.get(str(directory))
        if family.scripted:  # e.g. `mmhub eval oracle --env tabletop`
            config = family.config_class()
            return family(config.with_overrides(overrides) if overrides else config).eval()
    from mmhub.lerobot_policy import LeRobotPolicy, lerobot_pretrained_dir  # it imports this module

    pretrained = lerobot_pretrained_dir(directory)
    if pretrained is not None:  # trained by lerobot-train, e.g. its ACT as a baseline
        return LeRobotPolicy(pretrained, overrides)
    if not (directory / CONFIG_NAME).exists():
        raise CheckpointError(
            f"{directory} holds no policy: {CONFIG_NAME} is missing (it is neither an mmhub policy or run "
            "nor a LeRobot pretrained_model or lerobot-train output folder)"
        )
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
