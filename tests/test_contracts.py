"""Contracts every registered suite and family keeps, checked the day it is registered.

Suites: a valid schema and options dataclass, typed option parsing, seeded resets that repeat,
observations that hold exactly the schema's observation features and runtime keys (the
instruction `task` among them), and expert episodes whose frames validate. Families: config
round trip, save/load identity, clear errors for damaged checkpoints.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch
from mmhub.envs import get_suite

from mmhub.errors import CheckpointError
from mmhub.policy import CONFIG_NAME, WEIGHTS_NAME, load_policy
from mmhub.registry import POLICIES, SUITES
from mmhub.suite import OptionError

SUITE_NAMES = SUITES.names()
FAMILY_NAMES = POLICIES.names()


def observation_keys(schema, render: bool) -> set[str]:
    """What a reset/step observation must hold: every observation feature (images only when
    rendering) and every runtime key; annotations a suite may add for evaluation are allowed."""
    wanted = {
        f.name for f in schema.features if f.name.startswith("observation.") and (render or not f.is_visual)
    }
    return wanted | set(schema.runtime_keys)


def assert_same_observation(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for key in a:
        if isinstance(a[key], str):
            assert a[key] == b[key], key
        else:
            np.testing.assert_array_equal(np.asarray(a[key]), np.asarray(b[key]), err_msg=key)


@pytest.mark.parametrize("name", SUITE_NAMES)
def test_suite_declares_a_valid_schema_and_options(name):
    suite = get_suite(name)
    assert suite.name == name and suite.schema.suite == name and suite.options_class.suite == name
    assert "task" in suite.schema.runtime_keys  # every language family reads the instruction
    features = suite.schema.lerobot_features()
    assert "action" in features and "observation.state" in features  # LeRobot's own policies need them
    defaults = suite.options({})
    for field in dataclasses.fields(defaults):  # every option parses from its command-line text
        text = str(field.default).lower() if isinstance(field.default, bool) else str(field.default)
        assert getattr(suite.options({field.name: text}), field.name) == field.default
    with pytest.raises(OptionError, match=f"{name} .*take"):
        suite.options({"no_such_option": "1"}, "env")
    assert suite.options_class.describe() or not dataclasses.fields(defaults)


@pytest.mark.parametrize("name", SUITE_NAMES)
def test_seeded_reset_repeats_and_matches_the_schema(name):
    suite = get_suite(name)
    env = suite.make_env()
    try:
        first = env.reset(seed=3)
        allowed = observation_keys(suite.schema, render=False)
        assert (
            set(first) - {f.name for f in suite.schema.features if f.name.startswith("annotation.")}
            == allowed
        )
        assert isinstance(first["task"], str) and first["task"].strip()
        for key in allowed - set(suite.schema.runtime_keys):
            feature = suite.schema[key]
            assert np.asarray(first[key]).shape == feature.shape, key
        action = np.zeros(suite.schema["action"].shape, dtype=np.float32)
        stepped = env.step(action).observation
        assert stepped.keys() == first.keys()
        assert_same_observation(env.reset(seed=3), first)
        other = env.reset(seed=4)
        assert set(other) == set(first)
    finally:
        env.close()


@pytest.mark.slow
@pytest.mark.parametrize("name", SUITE_NAMES)
def test_expert_episode_validates_against_the_schema(name):
    suite = get_suite(name)
    episode = suite.record_episode(11)
    assert episode.frames and json.dumps(episode.metadata)
    for i, frame in enumerate(episode.frames):
        suite.schema.validate_frame(frame, f"{name} episode, frame {i}")
    assert len({frame["task"] for frame in episode.frames}) == 1  # one instruction per episode
    unknown = set(episode.metadata) - set(suite.schema.episode_metadata)
    assert not unknown, f"{name}: metadata keys {unknown} are not declared in the schema"


def reference_shapes(family: str) -> dict[str, list[int]]:
    """Feature shapes for a family's default windows, from the first suite whose schema has them."""
    keys = list(POLICIES.get(family).config_class().windows())
    for name in SUITE_NAMES:
        schema = get_suite(name).schema
        if all(k in schema.names for k in keys):
            return {k: list(schema[k].shape) for k in keys}
    raise AssertionError(f"no registered suite records every feature {family} reads: {keys}")


def built(family: str):
    cls = POLICIES.get(family)
    shapes = reference_shapes(family)
    config = cls.config_class(feature_shapes=shapes)
    stats = {
        k: {"mean": np.zeros(s), "std": np.ones(s), "min": -np.ones(s), "max": np.ones(s)}
        for k, s in shapes.items()
    }
    torch.manual_seed(0)
    return cls(config, stats=stats)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_config_round_trips(family):
    config = built(family).config
    payload = json.loads(json.dumps(config.to_dict()))
    assert payload["type"] == family
    assert POLICIES.get(family).config_class.from_dict(payload) == config


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_save_load_is_identity(family, tmp_path):
    policy = built(family)
    policy.save_pretrained(tmp_path)
    loaded = load_policy(tmp_path)
    assert type(loaded) is type(policy) and loaded.config == policy.config
    before, after = policy.state_dict(), loaded.state_dict()
    assert before.keys() == after.keys()
    for key in before:
        torch.testing.assert_close(after[key], before[key], rtol=0, atol=0, msg=key)


@pytest.mark.parametrize("family", FAMILY_NAMES)
def test_family_refuses_damaged_checkpoints(family, tmp_path):
    built(family).save_pretrained(tmp_path)
    weights = tmp_path / WEIGHTS_NAME
    weights.write_bytes(weights.read_bytes()[:40])
    with pytest.raises(CheckpointError, match="corrupt or truncated"):
        load_policy(tmp_path)
    (tmp_path / CONFIG_NAME).write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(tmp_path)
    weights.unlink()
    (tmp_path / CONFIG_NAME).write_text(json.dumps(built(family).config.to_dict()))
    with pytest.raises(CheckpointError, match=f"no {WEIGHTS_NAME}"):
        load_policy(tmp_path)
