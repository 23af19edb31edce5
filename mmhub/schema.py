"""The one declarative place per suite that says what a frame holds.

A `SuiteSchema` lists its `Feature`s; the recorder, the loader, the dataset card and each
policy's input spec are all derived from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# LeRobot stores these itself for every frame; a suite never declares them.
LEROBOT_DEFAULT_KEYS = ("timestamp", "frame_index", "episode_index", "index", "task_index")
VISUAL_DTYPES = ("video", "image")


class FrameError(ValueError):
    """A frame that does not match its suite's schema."""


@dataclass(frozen=True)
class Feature:
    """One per-frame feature: `dtype` and `shape` as LeRobot stores them, `names` per dimension."""

    name: str
    dtype: str
    shape: tuple[int, ...]
    names: tuple[str, ...] | None = None
    description: str = ""

    def __post_init__(self) -> None:
        if self.name in LEROBOT_DEFAULT_KEYS or self.name == "task":
            raise ValueError(f"feature name {self.name!r} is reserved by LeRobot")
        if self.dtype in VISUAL_DTYPES and (len(self.shape) != 3 or self.shape[2] != 3):
            raise ValueError(f"{self.name}: images must be (height, width, 3), got {self.shape}")
        if self.dtype == "string":
            raise ValueError(f"{self.name}: free text belongs in the per-frame `task`, not a feature")
        if self.names is not None and self.dtype not in VISUAL_DTYPES:
            if len(self.names) != int(np.prod(self.shape)):
                raise ValueError(f"{self.name}: {len(self.names)} names for shape {self.shape}")

    @property
    def is_visual(self) -> bool:
        return self.dtype in VISUAL_DTYPES

    def lerobot(self) -> dict:
        """This feature as an entry of LeRobot's `features` dict."""
        names = ["height", "width", "channels"] if self.is_visual else self.names
        return {"dtype": self.dtype, "shape": tuple(self.shape), "names": list(names) if names else None}

    def validate(self, value, where: str) -> np.ndarray:
        """Return `value` as the exact array LeRobot expects, or raise FrameError naming `where`."""
        expected = np.dtype(np.uint8) if self.is_visual else np.dtype(self.dtype)
        if not isinstance(value, np.ndarray):
            raise FrameError(f"{where}: {self.name} must be a numpy array, got {type(value).__name__}")
        if value.dtype != expected:
            raise FrameError(f"{where}: {self.name} has dtype {value.dtype}, expected {expected}")
        if tuple(value.shape) != tuple(self.shape):
            raise FrameError(f"{where}: {self.name} has shape {value.shape}, expected {self.shape}")
        if np.issubdtype(value.dtype, np.floating) and not np.all(np.isfinite(value)):
            bad = np.flatnonzero(~np.isfinite(value.reshape(-1)))[:5].tolist()
            raise FrameError(f"{where}: {self.name} has non-finite values at flat indices {bad}")
        return value


@dataclass(frozen=True)
class SuiteSchema:
    """Everything one suite records per frame, at `fps` frames per second."""

    suite: str
    fps: int
    features: tuple[Feature, ...]
    robot_type: str = "dual_ur5e"
    description: str = ""
    episode_metadata: dict[str, str] = field(default_factory=dict)  # key -> meaning
    # keys an environment's observations carry besides features: the instruction `task`, goals
    runtime_keys: dict[str, str] = field(default_factory=lambda: {"task": "the episode's instruction"})

    def __post_init__(self) -> None:
        names = [f.name for f in self.features]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"suite {self.suite}: duplicate features {duplicates}")
        clashes = sorted(set(names) & set(self.runtime_keys))
        if clashes:
            raise ValueError(f"suite {self.suite}: runtime keys {clashes} are also features")

    def __getitem__(self, name: str) -> Feature:
        for feature in self.features:
            if feature.name == name:
                return feature
        raise KeyError(f"suite {self.suite} has no feature {name!r}; it has {self.names}")

    @property
    def names(self) -> list[str]:
        return [f.name for f in self.features]

    @property
    def visual_features(self) -> list[Feature]:
        return [f for f in self.features if f.is_visual]

    def lerobot_features(self) -> dict[str, dict]:
        """The `features` argument of `LeRobotDataset.create`."""
        return {f.name: f.lerobot() for f in self.features}

    def validate_frame(self, frame: dict, where: str) -> dict:
        """Check a frame against the schema; return it ready for `LeRobotDataset.add_frame`: the
        features and the instruction `task`, without the other runtime keys (they are not recorded)."""
        missing = [n for n in self.names if n not in frame]
        if missing:
            raise FrameError(f"{where}: missing features {missing}")
        unknown = sorted(set(frame) - set(self.names) - set(self.runtime_keys) - {"task"})
        if unknown:
            raise FrameError(f"{where}: features {unknown} are not in the {self.suite} schema")
        task = frame.get("task")
        if not isinstance(task, str) or not task.strip():
            raise FrameError(f"{where}: task must be a non-empty string, got {task!r}")
        checked = {f.name: f.validate(frame[f.name], where) for f in self.features}
        checked["task"] = task
        return checked
