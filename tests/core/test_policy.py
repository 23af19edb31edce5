import json

import numpy as np
import pytest
import torch
from mmhub.policies.bc.configuration_bc import BCConfig
from mmhub.policies.bc.modeling_bc import BCPolicy

from mmhub.policy import CheckpointError, load_policy
from mmhub.registry import POLICIES, UnknownNameError

SHAPES = {"observation.state": [2], "action": [3]}
STATS = {
    "observation.state": {"mean": np.array([-0.5, 0.0]), "std": np.array([0.2, 0.01])},
    "action": {"mean": np.zeros(3), "std": np.ones(3)},
}


def _policy(**overrides) -> BCPolicy:
    torch.manual_seed(0)
    return BCPolicy(BCConfig(feature_shapes=SHAPES, **overrides), stats=STATS)


def test_forward_gives_a_loss_that_trains():
    policy = _policy(dropout=0.0)
    batch = {"observation.state": torch.randn(64, 2) * 0.1 - 0.5, "action": torch.zeros(64, 3)}
    batch["action"][:, 2] = (batch["observation.state"][:, 1] > 0).float()
    optimizer = torch.optim.Adam(policy.parameters(), lr=1e-2)
    first = float(policy(batch)["loss"])
    for _ in range(100):
        loss = policy(batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    assert float(loss) < 0.2 * first


def test_predict_spread_comes_from_monte_carlo_dropout():
    policy = _policy(dropout=0.3)
    observation = {"observation.state": np.array([-0.5, 0.01], dtype=np.float32)}
    prediction = policy.predict(observation, samples=200)
    assert prediction.samples.shape == (200, 3) and prediction.mean.shape == (3,)
    assert (prediction.std > 0).all()
    assert torch.allclose(policy.predict(observation, samples=1).std, torch.zeros(3))
    action = policy.select_action(observation)  # deterministic
    np.testing.assert_array_equal(action, policy.select_action(observation))


def test_save_and_load_round_trip_exactly(tmp_path):
    policy = _policy()
    policy.save_pretrained(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["config.json", "model.safetensors"]
    assert json.loads((tmp_path / "config.json").read_text())["type"] == "bc"
    loaded = load_policy(tmp_path)
    observation = {"observation.state": np.array([-0.3, 0.02], dtype=np.float32)}
    np.testing.assert_array_equal(loaded.select_action(observation), policy.select_action(observation))
    assert loaded.config == policy.config


def test_corrupt_or_mismatched_checkpoints_are_named(tmp_path):
    _policy().save_pretrained(tmp_path)
    weights = tmp_path / "model.safetensors"
    weights.write_bytes(weights.read_bytes()[:100])
    with pytest.raises(CheckpointError, match="model.safetensors is corrupt or truncated"):
        load_policy(tmp_path)
    _policy(hidden_dims=[8]).save_pretrained(tmp_path)
    config = json.loads((tmp_path / "config.json").read_text())
    (tmp_path / "config.json").write_text(json.dumps({**config, "hidden_dims": [16]}))
    with pytest.raises(CheckpointError, match="does not fit its config.json"):
        load_policy(tmp_path)
    (tmp_path / "config.json").write_text("{not json")
    with pytest.raises(CheckpointError, match="not valid JSON"):
        load_policy(tmp_path)
    with pytest.raises(CheckpointError, match="config.json is missing"):
        load_policy(tmp_path / "nowhere")


def test_registry_and_overrides():
    assert "bc" in POLICIES.names()
    with pytest.raises(UnknownNameError, match="unknown policy family 'gpt'; known: bc"):
        POLICIES.get("gpt")
    config = BCConfig().with_overrides({"steps": "10", "hidden_dims": "[32, 32]"})
    assert config.steps == 10 and config.hidden_dims == [32, 32]
    with pytest.raises(ValueError, match="no field 'stepz'"):
        BCConfig().with_overrides({"stepz": "1"})
