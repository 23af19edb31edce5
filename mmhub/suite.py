"""What every task suite provides: a schema, typed options, a seeded environment, and an expert.

A suite's module declares its schema and its options dataclass and imports no simulator at module
level, so listing suites and validating datasets stay light; the environment and the expert are
imported when `build_env` / `run_expert` run. Options are typed fields (`option(...)`) filled by
one parser from code (`make_env("slip", object=3)`) or the command line (`--option object=3`), with
one error message for all suites.
"""

from __future__ import annotations

import dataclasses
import typing
from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from mmhub.schema import SuiteSchema

Scope = Literal["env", "collect", "both"]  # where an option applies: rollouts, demonstrations, or both
TRUE_WORDS, FALSE_WORDS = ("true", "1", "yes"), ("false", "0", "no")


class OptionError(ValueError):
    """A suite option that is unknown, of the wrong type, or out of range."""


def option(default: Any, help: str, choices: tuple | None = None, scope: Scope = "both", label: str = ""):  # noqa: A002
    """A typed suite option: its default, a one-line help, allowed values, and where it applies."""
    return field(default=default, metadata={"help": help, "choices": choices, "scope": scope, "label": label})


@dataclass(frozen=True)
class SuiteOptions:
    """A suite's options; subclasses add `option(...)` fields and may check ranges in __post_init__."""

    suite: ClassVar[str] = ""

    @classmethod
    def fields(cls, scope: Scope = "both") -> list[dataclasses.Field]:
        return [
            f for f in dataclasses.fields(cls) if scope == "both" or f.metadata["scope"] in (scope, "both")
        ]

    @classmethod
    def parse(cls, values: Mapping[str, Any], scope: Scope = "both") -> SuiteOptions:
        """Options from native values or command-line text; OptionError names what is wrong."""
        allowed = {f.name: f for f in cls.fields(scope)}
        unknown = sorted(set(values) - set(allowed))
        if unknown:
            what = {"env": "environments", "collect": "demonstrations", "both": "options"}[scope]
            takes = f"take options {sorted(allowed)}" if allowed else "take no options"
            raise OptionError(f"{cls.suite} {what} {takes}; got {unknown}")
        hints = typing.get_type_hints(cls)
        parsed = {
            name: _convert(cls.suite, allowed[name], hints[name], value) for name, value in values.items()
        }
        return cls(**parsed)

    def to_dict(self, scope: Scope = "both") -> dict[str, Any]:
        """JSON-ready values of the options that apply in `scope` (what a dataset records)."""
        return {f.name: getattr(self, f.name) for f in self.fields(scope)}

    @classmethod
    def describe(cls) -> list[str]:
        """One line per option: name, type, default, allowed values, scope and help."""
        hints = typing.get_type_hints(cls)
        lines = []
        for f in cls.fields():
            kind = getattr(hints[f.name], "__name__", str(hints[f.name]))
            meta = f.metadata
            choices = f" one of {list(meta['choices'])}" if meta["choices"] else ""
            lines.append(
                f"{f.name} ({kind}, default {f.default!r}{choices}; {meta['scope']}): {meta['help']}"
            )
        return lines


def _convert(suite: str, spec: dataclasses.Field, kind: Any, value: Any) -> Any:
    name, choices = spec.metadata.get("label") or spec.name, spec.metadata["choices"]
    optional = type(None) in typing.get_args(kind)
    base = next((k for k in typing.get_args(kind) if k is not type(None)), kind)
    if optional and (value is None or (isinstance(value, str) and value.lower() in ("none", "null", ""))):
        return None
    if base is bool:
        result = flag_option(value, name)
    elif base in (int, float):
        try:
            if isinstance(value, bool) or (
                base is int and isinstance(value, float) and not value.is_integer()
            ):
                raise ValueError
            result = base(value)
        except (TypeError, ValueError):
            raise OptionError(f"{suite} {name} must be a number ({base.__name__}), got {value!r}") from None
    else:
        result = str(value)
    if choices and result not in choices:
        raise OptionError(f"unknown {name} {result!r} for {suite}; choose from {tuple(choices)}")
    return result


def flag_option(value: bool | str, name: str) -> bool:
    """A yes/no option, as given in code (bool) or on the command line (text)."""
    if isinstance(value, str):
        if value.lower() not in TRUE_WORDS + FALSE_WORDS:
            raise OptionError(f"{name} must be true or false, got {value!r}")
        return value.lower() in TRUE_WORDS
    if not isinstance(value, bool | np.bool_ | int):
        raise OptionError(f"{name} must be true or false, got {value!r}")
    return bool(value)


@dataclass
class Episode:
    """One recorded demonstration: its frames (schema features + `task`) and per-episode metadata."""

    frames: list[dict[str, Any]]
    metadata: dict[str, Any] = field(default_factory=dict)


@dataclass
class StepResult:
    observation: dict[str, Any]
    reward: float
    done: bool
    info: dict[str, Any]


class SuiteEnv(ABC):
    """A suite's environment as policies see it: observations are schema features plus the
    schema's runtime keys (the instruction `task`, goals)."""

    @abstractmethod
    def reset(self, seed: int) -> dict[str, Any]: ...

    @abstractmethod
    def step(self, action: np.ndarray) -> StepResult: ...

    @abstractmethod
    def success(self) -> bool: ...

    def executed_action(self, action: np.ndarray) -> np.ndarray:
        """`action` as this env carries it out, in the dataset's terms (a discrete choice as its
        one-hot, a gripper output as open or closed): what a rollout records, so that a model
        trained on recorded actions (the reward model) scores what happened."""
        return np.asarray(action, dtype=np.float32)

    def close(self) -> None:  # noqa: B027 - most suites hold nothing to release
        pass


class Suite(ABC):
    """A task suite, declared by name and module path in `mmhub.envs` (see `mmhub.registry`)."""

    name: ClassVar[str]
    schema: ClassVar[SuiteSchema]
    options_class: ClassVar[type[SuiteOptions]] = SuiteOptions
    max_steps: ClassVar[int] = 1000  # control steps after which a rollout is cut off

    def options(self, values: Mapping[str, Any] | SuiteOptions | None = None, scope: Scope = "both"):
        """The typed options for `values` (already typed options pass through)."""
        if isinstance(values, SuiteOptions):
            return values
        return self.options_class.parse(dict(values or {}), scope)

    def schema_for(self, options: SuiteOptions) -> SuiteSchema:
        """The schema of a dataset collected with `options`: `schema`, unless a collect option adds
        a feature (slip's `grasp_camera`). A dataset keeps the schema of its first batch."""
        return self.schema

    def step_limit(self, options: Mapping[str, Any]) -> int:
        """Control steps after which a rollout under `options` is cut off."""
        return self.max_steps

    def make_env(self, render: bool = False, **options: Any) -> SuiteEnv:
        """An environment for rollouts; `options` are parsed and checked first."""
        return self.build_env(self.options(options, "env"), render)

    def record_episode(self, seed: int, **options: Any) -> Episode:
        """Run the scripted expert from `seed` and return the episode it produced."""
        return self.run_expert(seed, self.options(options, "collect"))

    def episode_job(self, base_seed: int, index: int, options: dict[str, Any]) -> tuple[int, dict[str, Any]]:
        """The seed and option overrides episode `index` of a collection is recorded with, given its
        batch's `options`: by default an independent seed per episode; a suite whose episodes come
        in groups (tabletop: the pick and the pour of one scene) gives the group one seed."""
        from mmhub.collect import episode_seed

        return episode_seed(base_seed, index), {}

    @abstractmethod
    def build_env(self, options: SuiteOptions, render: bool) -> SuiteEnv: ...

    @abstractmethod
    def run_expert(self, seed: int, options: SuiteOptions) -> Episode: ...

    def rollout_conditions(self, options: dict[str, Any]) -> list[dict[str, Any]]:
        """The env options a closed-loop evaluation runs under (a suite may expand them, e.g. to
        every object of its set); by default just the ones given."""
        return [dict(options)]

    def counterfactual_descriptions(self, record: dict[str, Any]) -> dict[str, tuple[str, str]]:
        """{aspect: (matching, non-matching)}: descriptions of a recorded episode (its metadata) that
        differ in one aspect, to test a reward model on what it must tell apart; none by default."""
        return {}

    def scene_alternatives(self, record: dict[str, Any], rng: np.random.Generator) -> list[str]:
        """Instructions the recorded episode's scene could have had instead (another of its objects,
        another amount), each a fresh sentence: negatives a reward model meets in the same scene;
        none by default."""
        return []

    def report_rollouts(self, report, results: list, out) -> None:  # noqa: B027 - most add nothing
        """Add suite-specific tables and figures about closed-loop rollouts to an evaluation report."""
