"""What every task suite provides: a schema, a seeded environment, and a scripted expert."""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from mmhub.schema import SuiteSchema


@dataclass
class Episode:
    """One recorded demonstration: its frames (schema features + `task`) and per-episode metadata."""

    frames: list[dict[str, Any]]
    metadata: dict[str, Any] = field(default_factory=dict)


@dataclass
class StepResult:
    observation: dict[str, np.ndarray]
    reward: float
    done: bool
    info: dict[str, Any]


class SuiteEnv(ABC):
    """A suite's environment as policies see it: observations are schema features."""

    @abstractmethod
    def reset(self, seed: int) -> dict[str, np.ndarray]: ...

    @abstractmethod
    def step(self, action: np.ndarray) -> StepResult: ...

    @abstractmethod
    def success(self) -> bool: ...

    def close(self) -> None:  # noqa: B027 - most suites hold nothing to release
        pass


class Suite(ABC):
    """A task suite: registered by name in `mmhub.registry.SUITES`."""

    name: str
    schema: SuiteSchema
    max_steps: int = 1000  # control steps after which a rollout is cut off

    @abstractmethod
    def make_env(self, render: bool = False, **options: Any) -> SuiteEnv: ...

    @abstractmethod
    def record_episode(self, seed: int, **options: Any) -> Episode:
        """Run the scripted expert from `seed` and return the episode it produced."""

    def rollout_conditions(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """The env options a closed-loop evaluation runs under (a suite may expand them, e.g. to
        every object of its set); by default just the ones given."""
        return [dict(options)]

    def report_rollouts(self, report, results: list, out) -> None:  # noqa: B027 - most add nothing
        """Add suite-specific tables and figures about closed-loop rollouts to an evaluation report."""


def flag_option(value: bool | str, name: str) -> bool:
    """A yes/no suite option, as given in code (bool) or on the command line (text)."""
    if isinstance(value, str):
        if value.lower() not in ("true", "false", "1", "0", "yes", "no"):
            raise ValueError(f"{name} must be true or false, got {value!r}")
        return value.lower() in ("true", "1", "yes")
    return bool(value)
