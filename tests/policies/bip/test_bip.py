"""BIP and ProMP on synthetic demonstrations: basis fits, phase tracking, stop and reversal, persistence."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from mmhub.policies.bip.configuration_bip import BIPConfig
from mmhub.policies.bip.modeling_bip import BIPPolicy
from mmhub.policies.primitives.basis import Basis
from mmhub.policies.primitives.representation import Representation, modalities_from_config
from mmhub.policies.promp.configuration_promp import ProMPConfig
from mmhub.policies.promp.modeling_promp import ProMPPolicy

from mmhub.policy import load_policy

MODALITIES = {
    "joints": {
        "feature": "observation.joints",
        "dims": [0, 2],
        "basis": "gaussian",
        "size": 7,
        "width": 0.02,
    },
    "command": {"feature": "action", "dims": [0, 2], "basis": "gaussian", "size": 7, "width": 0.02},
}


def curve(phase, offset):
    """A 2-d motion whose shape is the same for every demo; `offset` moves its start only."""
    return np.stack([np.sin(np.pi * phase) + offset * (1 - phase), phase**2], axis=-1)


def demos(rng, count=12):
    out = []
    for _ in range(count):
        length = int(rng.integers(60, 100))
        phase = np.linspace(0, 1, length)
        joints = curve(phase, rng.uniform(-0.2, 0.2)) + rng.normal(0, 0.005, (length, 2))
        command = curve(np.minimum(phase + 2 / length, 1), 0.0)
        out.append(
            {"observation.joints": joints, "action": np.concatenate([command, np.ones((length, 2))], 1)}
        )
    return out


def dataset(episodes):
    """Just what `fit` reads from a WindowedDataset: its episodes and their per-episode values."""
    return SimpleNamespace(
        episodes=list(range(len(episodes))),
        episode_values=lambda key: [torch.from_numpy(e[key]) for e in episodes],
    )


def config(cls, **overrides):
    fields = dict(
        input_features=["observation.joints"],
        modalities=MODALITIES,
        observed=["joints"],
        action_size=4,
        lookahead_steps=0.0,
        noise_scale=1.0,  # synthetic demos: the basis-fit residual is the true observation noise
    )
    return cls(**{**fields, **overrides})


def test_bases_follow_their_definitions():
    phase = np.linspace(0, 1, 5)
    gauss = Basis("gaussian", 5, 0.1)(phase)
    assert gauss.shape == (5, 5)
    np.testing.assert_allclose(np.diag(gauss), 1.0)  # centres evenly spaced over [0, 1]
    np.testing.assert_allclose(gauss[0, 1], np.exp(-(0.25**2) / 0.2))  # width is the variance
    sig = Basis("sigmoidal", 11, 0.15)(np.linspace(0, 1, 50))
    assert np.all(np.diff(sig, axis=0) > 0)
    assert Basis("polynomial", 5)(phase).shape == (5, 6)
    with pytest.raises(ValueError, match="unknown basis kind"):
        Basis("fourier", 3, 0.1)


def test_representation_reconstructs_demonstrations():
    rng = np.random.default_rng(0)
    data = demos(rng)
    rep = Representation.fit(modalities_from_config(MODALITIES), data)
    weights, residual = rep.encode(data[0])
    assert weights.shape == (rep.num_weights,) and residual.shape == (rep.num_dims,)
    phase = np.linspace(0, 1, len(data[0]["action"]))
    rebuilt = rep.unscaled(rep.values(weights, phase, ["joints"]), ["joints"])
    error = np.abs(rebuilt - data[0]["observation.joints"])
    assert error.mean() < 0.02 and error.max() < 0.08  # Gaussians fit worst at the edges
    np.testing.assert_allclose(
        rep.design(0.3, ["joints", "command"]) @ weights,
        rep.values(weights, np.array(0.3), ["joints", "command"]),
    )


def fitted(cls=BIPPolicy, config_cls=BIPConfig, **overrides):
    rng = np.random.default_rng(1)
    policy = cls(config(config_cls, **overrides))
    policy.fit(dataset(demos(rng)))
    return policy


def test_bip_tracks_the_phase_of_a_new_demonstration():
    policy = fitted()
    held_out = demos(np.random.default_rng(99), count=1)[0]
    estimate = policy.track_phase({"observation.joints": held_out["observation.joints"]})
    truth = np.linspace(0, 1, len(estimate))
    assert np.abs(estimate - truth).mean() < 0.08


def test_bip_phase_stops_when_held_and_runs_back_when_pulled_back():
    policy = fitted()
    length = 80
    phase = np.linspace(0, 1, length)
    motion = curve(phase, 0.0)
    policy.reset()
    for t in range(48):  # 60% of the way, then the motion is held still
        policy.select_action({"observation.joints": motion[t]})
    at_hold = float(policy.filter.phase.mean())
    for _ in range(30):
        policy.select_action({"observation.joints": motion[47]})
    held = float(policy.filter.phase.mean())
    assert abs(held - at_hold) < 0.08, "the phase stops while the motion is held"
    for t in range(47, 20, -1):  # pulled back toward the start
        policy.select_action({"observation.joints": motion[t]})
    assert float(policy.filter.phase_velocity.mean()) < 0, "a motion run backwards gets a negative velocity"
    assert float(policy.filter.phase.mean()) < held - 0.1


def test_bip_releases_after_the_phase_threshold_and_round_trips(tmp_path):
    policy = fitted()
    motion = curve(np.linspace(0, 1, 80), 0.0)
    policy.reset()
    actions = [policy.select_action({"observation.joints": q}) for q in motion]
    assert actions[0][2:].tolist() == [1.0, 1.0] and actions[-1][2:].tolist() == [-1.0, -1.0]
    assert np.abs(actions[40][:2] - motion[41]).max() < 0.15, "commands follow the demonstrated motion"
    policy.save_pretrained(tmp_path / "bip")
    loaded = load_policy(tmp_path / "bip")
    loaded.reset()
    again = [loaded.select_action({"observation.joints": q}) for q in motion]
    np.testing.assert_allclose(np.array(actions), np.array(again), atol=1e-6)
    prediction = loaded.predict({"observation.joints": motion[-1]}, samples=200)
    assert prediction.samples.shape[0] == 200 and prediction.extras["phase"] > 0.9


def test_bip_reset_can_change_the_observed_modalities():
    policy = fitted()
    motion = curve(np.linspace(0, 1, 80), 0.0)
    policy.reset()
    actions = [policy.select_action({"observation.joints": q}) for q in motion[:30]]
    before = policy.filter
    policy.reset(observed=["joints"])
    assert policy.filter is not before and policy.filter.observed == ["joints"] == policy.config.observed
    again = [policy.select_action({"observation.joints": q}) for q in motion[:30]]
    np.testing.assert_array_equal(np.array(actions), np.array(again))  # a fresh filter, same behaviour
    with pytest.raises(ValueError, match="not among"):
        policy.reset(observed=["wrench"])


def test_promp_conditions_on_observations_with_a_clock():
    policy = fitted(ProMPPolicy, ProMPConfig)
    motion = curve(np.linspace(0, 1, 80), 0.15)
    policy.reset()
    first = policy.select_action({"observation.joints": motion[0]})
    assert first.shape == (4,)
    for q in motion[1:]:
        action = policy.select_action({"observation.joints": q})
    assert policy.phase == 1.0 and action[2:].tolist() == [-1.0, -1.0]
    before = policy.mu.copy()
    assert policy.predict({"observation.joints": motion[-1]}, samples=5).samples.shape[:1] == (5,)
    np.testing.assert_array_equal(policy.mu, before)  # predicting does not advance the belief


def test_unfitted_and_misconfigured_policies_say_so():
    with pytest.raises(ValueError, match="not among"):
        BIPPolicy(config(BIPConfig, observed=["wrench"]))
    with pytest.raises(RuntimeError, match="has not been fitted"):
        BIPPolicy(config(BIPConfig)).select_action({"observation.joints": np.zeros(2)})


@pytest.mark.slow
def test_train_and_eval_bip_on_recorded_insertion_demos(tmp_path):
    import json

    from mmhub.cli import main

    data = tmp_path / "ins"
    assert main(["collect", "insertion", "--episodes", "3", "--modality", "teleop", "--root", str(data)]) == 0
    assert main(["train", "bip", "--dataset", str(data), "--out", str(tmp_path / "bip")]) == 0
    policy = load_policy(tmp_path / "bip")
    assert policy.config.num_demos == 3, "a closed-form family keeps every demo as an ensemble member"
    code = main(
        [
            "eval",
            str(tmp_path / "bip"),
            "--env",
            "insertion",
            "--episodes",
            "1",
            "--variation",
            "--dataset",
            str(data),
            "--out",
            str(tmp_path / "eval"),
        ]
    )
    assert code == 0
    metrics = json.loads((tmp_path / "eval" / "metrics.json").read_text())
    assert 0.0 <= metrics["success_rate"] <= 1.0 and metrics["env_options"] == {"variation": True}
    assert metrics["offline"]["phase_tracking_error"] < 0.2
