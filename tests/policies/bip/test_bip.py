"""BIP and ProMP on synthetic demonstrations: basis fits, phase tracking, stop and reversal, persistence."""

from types import SimpleNamespace

import numpy as np
import pytest
import torch
from mmhub.policies.bip.admittance import SENSOR_IN_TCP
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
        tare=[],
        action_size=4,
        lookahead_steps=0.0,
        noise_scale=1.0,  # synthetic demos: the basis-fit residual is the true observation noise
    )
    if cls is BIPConfig:
        fields["admittance_gain"] = 0.0  # no object, tools or wrench here (see the carried demos)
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


def fitted(cls=BIPPolicy, config_cls=BIPConfig, make_demos=demos, **overrides):
    rng = np.random.default_rng(1)
    policy = cls(config(config_cls, **overrides))
    policy.fit(dataset(make_demos(rng)))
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


# --- a carried object: its path, the tools that hold it and the wrists' forces -------------------
CARRIED = {
    **MODALITIES,
    "object": {
        "feature": "observation.environment_state",
        "dims": [0, 3],
        "basis": "gaussian",
        "size": 7,
        "width": 0.02,
    },
    "tcp": {"feature": "observation.tcp", "dims": [0, 14], "basis": "polynomial", "size": 1},
    "wrench": {"feature": "observation.wrench", "dims": [0, 12], "basis": "polynomial", "size": 1},
}
TOOLS = np.tile([0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0], 2)  # both tools at the origin, world-aligned


def carried(joints, wrench=None):
    """A frame of the carried-object demos: the object moves along +x with the first joint."""
    return {
        "observation.joints": joints,
        "observation.environment_state": np.array([0.2 * joints[1], 0.0, 0.1]),
        "observation.tcp": TOOLS,
        "observation.wrench": np.zeros(12) if wrench is None else wrench,
    }


def carried_demos(rng, count=12):
    out = []
    for demo in demos(rng, count):
        frames = [carried(q) for q in demo["observation.joints"]]
        arrays = {k: np.stack([f[k] for f in frames]) for k in frames[0]}
        arrays["observation.tcp"] = arrays["observation.tcp"] + rng.normal(
            0, 1e-3, arrays["observation.tcp"].shape
        )
        arrays["observation.wrench"] = rng.normal(0, 0.3, arrays["observation.wrench"].shape)
        out.append({**arrays, "action": demo["action"]})
    return out


def arm_forces(world_force):
    """Both wrists' readings (sensor frames) of `world_force` each, tools world-aligned."""
    force = np.asarray(SENSOR_IN_TCP).T @ world_force
    return np.concatenate([force, np.zeros(3), force, np.zeros(3)])


def feeling(**overrides) -> dict:
    """The config of a BIP that carries the synthetic object and feels the wrists, tared."""
    return dict(
        input_features=list(carried(np.zeros(2))),
        modalities=CARRIED,
        observed=["joints", "object", "wrench"],
        tare=["wrench"],
        admittance_gain=1e-3,
        **overrides,
    )


def test_resistance_along_the_predicted_path_slows_the_phase_and_a_pull_speeds_it():
    # the wrists' 0.3 N noise stays under the dead band; 5 N per arm does not
    fields = feeling(admittance_dead_band=2.0)
    motion = curve(np.linspace(0, 1, 80), 0.0)
    advance = {}
    for label, world_force in {"free": 0.0, "resisted": 5.0, "pulled along": -5.0}.items():
        policy = fitted(make_demos=carried_demos, **fields)
        policy.reset()
        for t in range(30):
            policy.select_action(carried(motion[t]))
        start = float(policy.filter.phase.mean())
        for t in range(30, 40):  # the motion goes on; the wrists feel the force along +x
            policy.select_action(carried(motion[t], arm_forces([world_force, 0.0, 0.0])))
        advance[label] = float(policy.filter.phase.mean()) - start
        assert policy.resistance == pytest.approx(2 * world_force, abs=0.5)  # both wrists, along +x
    assert advance["resisted"] < advance["free"] - 0.02
    assert advance["pulled along"] > advance["free"] + 0.02
    blind = fitted(make_demos=carried_demos, **{**fields, "observed": ["joints", "object"]})
    assert blind.admittance is None, "a BIP that does not observe the F/T sensors does not feel them"


def test_a_long_pull_speeds_the_phase_up_to_the_cap_and_no_further():
    motion = curve(np.linspace(0, 1, 80), 0.0)
    fastest = {}
    for label, cap in {"uncapped": 0.0, "capped": 1.5}.items():
        policy = fitted(make_demos=carried_demos, **feeling(admittance_max_speedup=cap))
        policy.reset()
        for t in range(30):
            policy.select_action(carried(motion[t]))
        fastest[label] = 0.0
        for t in range(30, 40):  # pulled along +x by 10 N per wrist
            policy.select_action(carried(motion[t], arm_forces([-10.0, 0.0, 0.0])))
            fastest[label] = max(fastest[label], float(policy.filter.phase_velocity.max()))
        demo_pace = float(policy.phase_velocity.max())
    assert fastest["uncapped"] > 2 * demo_pace, "the integral winds up without the cap"
    assert fastest["capped"] <= 1.5 * demo_pace + 1e-12


def test_a_constant_wrench_bias_is_tared_away_on_the_first_reading():
    fields = feeling()
    motion = curve(np.linspace(0, 1, 80), 0.0)
    runs = {}
    for label, bias in {"true": 0.0, "biased": 15.0}.items():
        policy = fitted(make_demos=carried_demos, **fields)
        policy.reset()
        actions = [policy.select_action(carried(q, np.full(12, bias))) for q in motion[:40]]
        runs[label] = (np.array(actions), float(policy.filter.phase.mean()))
    np.testing.assert_allclose(runs["biased"][0], runs["true"][0], atol=1e-6)
    untared = fitted(make_demos=carried_demos, **{**fields, "tare": []})
    untared.reset()
    for q in motion[:40]:
        untared.select_action(carried(q, np.full(12, 15.0)))
    assert abs(float(untared.filter.phase.mean()) - runs["true"][1]) > 0.05, (
        "without the tare the bias misleads"
    )


def test_unfitted_and_misconfigured_policies_say_so():
    with pytest.raises(ValueError, match="not among"):
        BIPPolicy(config(BIPConfig, observed=["wrench"]))
    with pytest.raises(ValueError, match="admittance_gain needs"):
        BIPPolicy(config(BIPConfig, admittance_gain=1e-3))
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


def test_the_wrist_forces_in_the_world_frame_come_from_what_the_policy_observes():
    """The admittance rotates the F/T readings with the observed tool poses (SENSOR_IN_TCP); on the
    insertion scene that equals the simulator's own sensor frames."""
    from mmhub.envs import make_env
    from mmhub.policies.bip.admittance import wrist_force_world

    env = make_env("insertion", variation=True)
    try:
        obs = env.reset(0)
        env.disturb("hold", 40)
        action = np.concatenate([obs["observation.joints"][:12] + 0.03, [1.0, 1.0]]).astype(np.float32)
        for _ in range(8):  # the arms strain against the partner's grip
            obs = env.step(action).observation
        world = env.world.wrench_world()
        expected = world[:3] + world[6:9]
        assert np.linalg.norm(expected) > 2.0
        observed = wrist_force_world(
            obs["observation.wrench"], obs["observation.tcp"], np.array(SENSOR_IN_TCP)
        )
        np.testing.assert_allclose(observed, expected, atol=1e-3 * np.linalg.norm(expected))
    finally:
        env.close()
