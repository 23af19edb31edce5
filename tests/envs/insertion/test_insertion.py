"""The insertion suite: experts that succeed, disturbances that fail a controller ignoring the partner,
a dataset stock LeRobot opens."""

import json

import numpy as np
import pytest
from mmhub.envs import get_suite, make_env
from mmhub.envs.insertion.disturbances import (
    KINDS,
    SAFE_FORCE,
    Disturbance,
    grasp_slip_force,
    parse_disturbances,
)
from mmhub.envs.insertion.env import run_demonstration
from mmhub.envs.insertion.world import SEATED_HEIGHT

from mmhub.collect import collect
from mmhub.suite import OptionError


@pytest.mark.parametrize("modality", ["teleop", "kinesthetic"])
def test_expert_inserts_the_bracket(modality):
    env = make_env("insertion", variation=True)
    try:
        observations, _, expert = run_demonstration(env, modality, seed=0)
        wrenches = np.array([o["observation.wrench"] for o in observations])
        assert env.success(), "all four grommets seated and both grippers open"
        assert env.world.bracket_pose()[0][2] < SEATED_HEIGHT + 0.006
    finally:
        env.close()
    forces = np.linalg.norm(wrenches[:, :3] + wrenches[:, 6:9], axis=1)
    if modality == "kinesthetic":
        assert np.median(forces) > 3.0, "the demonstrator's push dominates the wrenches"
    else:
        assert expert.plan.attempts == 2, "seed 0 misses the holes first, backs off and re-centres"
        assert np.median(forces) < 2.0, "teleop wrenches are quiet except on contact"
        assert forces.max() > 5.0, "landing on a peg top shows in the wrenches"


def replay(env, actions, disturb: str = "", extra_steps: int = 40):
    """Run `actions` open loop (a time-indexed controller), then hold the last one for a while."""
    env.schedule = parse_disturbances(disturb)
    env.reset(0)
    for action in [*actions, *[actions[-1]] * extra_steps]:
        result = env.step(action)
        if result.done:
            break
    return env.success(), result.info, env.steps


def test_every_disturbance_stops_a_time_indexed_replay_by_force():
    env = make_env("insertion")
    try:
        _, actions, _ = run_demonstration(env, "kinesthetic", seed=0)  # the shortest modality
        success, info, _ = replay(env, actions)
        assert success and info["peak_force"] == 0.0 and not info["force_stop"], "undisturbed, it inserts"
        for kind in KINDS:
            success, info, steps = replay(env, actions, f"{kind}@20:40")
            assert not success, f"{kind}: a replay that ignores the partner must not count as a success"
            assert info["force_stop"] and info["peak_force"] > SAFE_FORCE, kind
            assert 20 < steps <= 60, f"{kind}: stopped while the partner held the bracket, at step {steps}"
            assert len(info["force_trace"]) == steps and max(info["force_trace"][:20]) == 0.0
    finally:
        env.close()


def test_the_safe_force_is_below_what_the_grasp_holds():
    env = make_env("insertion")
    try:
        assert grasp_slip_force(env, np.array([0.0, -1.0, 0.0])) > SAFE_FORCE, "the weakest direction (-y)"
        clean = env.world.observe()
        env.offset_readings(wrench=np.full(12, 5.0), joints=np.full(14, 0.1))
        shifted = env.world.observe()
        np.testing.assert_allclose(shifted["wrench"], clean["wrench"] + 5.0, atol=1e-9)
        np.testing.assert_allclose(shifted["joints"], clean["joints"] + 0.1, atol=1e-9)
    finally:
        env.close()


def test_disturbance_specs_are_read_or_refused():
    assert parse_disturbances("pull_back@120:30, hold@60:40") == (
        Disturbance("hold", 60, 40),
        Disturbance("pull_back", 120, 30),
    )
    for spec, message in (
        ("push@10:5", "unknown disturbance 'push'"),
        ("hold@ten:5", "must read KIND@STEP:DURATION"),
        ("hold@10:0", "DURATION >= 1"),
        ("hold@10:20,slow@25:5", "overlap"),
    ):
        with pytest.raises(OptionError, match=message):
            get_suite("insertion").make_env(disturb=spec)


def test_the_wrench_bias_option_offsets_every_force_reading_from_each_reset():
    clean, biased = make_env("insertion"), make_env("insertion", wrench_bias=15.0)
    try:
        for _ in range(2):  # it survives a reset
            shift = biased.reset(0)["observation.wrench"] - clean.reset(0)["observation.wrench"]
        np.testing.assert_allclose(shift, np.tile([15.0, 15.0, 15.0, 0.0, 0.0, 0.0], 2), atol=1e-4)
    finally:
        clean.close()
        biased.close()


def test_bad_actions_and_options_are_refused():
    suite = get_suite("insertion")
    with pytest.raises(ValueError, match="unknown teaching modality 'mouse'"):
        suite.record_episode(0, modality="mouse")
    with pytest.raises(ValueError, match="variation must be true or false"):
        suite.record_episode(0, variation="maybe")
    env = suite.make_env()
    try:
        env.reset(0)
        with pytest.raises(ValueError, match="14 finite values"):
            env.step(np.zeros(12))
        with pytest.raises(ValueError, match="14 finite values"):
            env.step(np.full(14, np.nan))
    finally:
        env.close()


@pytest.mark.slow
def test_collect_kinesthetic_then_append_varied_starts_opens_in_stock_lerobot(tmp_path):
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    root = collect("insertion", 1, tmp_path / "ins", workers=1, options={"modality": "kinesthetic"})
    collect(
        "insertion", 2, root, workers=1, append=True, options={"modality": "kinesthetic", "variation": True}
    )
    ds = LeRobotDataset("local/insertion", root=root, video_backend="pyav")
    assert ds.num_episodes == 2
    frame = ds[ds.num_frames // 2]
    for key, shape in {
        "observation.joints": (14,),
        "observation.tcp": (14,),
        "observation.environment_state": (7,),
        "observation.wrench": (12,),
        "observation.tactile": (58,),
        "action": (14,),
        "observation.images.agentview": (3, 96, 128),
        "observation.images.wrist_left": (3, 64, 64),
    }.items():
        assert tuple(frame[key].shape) == shape, key
    assert "bracket" in frame["task"]
    episodes = [
        json.loads(line) for line in (root / "meta" / "mmhub_episodes.jsonl").read_text().splitlines()
    ]
    assert [e["variation"] for e in episodes] == [False, True], "the appended batch has its own options"
    assert all(e["teaching_modality"] == "kinesthetic" and e["expert_success"] for e in episodes)
