"""The insertion suite: experts that succeed, disturbance hooks, a dataset stock LeRobot opens."""

import json

import numpy as np
import pytest
from mmhub.envs import get_suite, make_env
from mmhub.envs.insertion.env import run_demonstration
from mmhub.envs.insertion.expert import EXPERTS
from mmhub.envs.insertion.world import SEATED_HEIGHT

from mmhub.collect import collect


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


def test_hold_stops_the_bracket_and_pull_back_moves_it_home():
    env = make_env("insertion")
    try:
        env.reset(1)
        expert = EXPERTS["teleop"](env.world, env.rng)
        for _ in range(30):
            env.step(np.concatenate(expert.step()))
        before = env.world.bracket_pose()[0]
        env.hold(steps=10)
        for _ in range(10):
            env.step(np.concatenate(expert.step()))
        held = env.world.bracket_pose()[0]
        assert np.linalg.norm(held - before) < 0.01, "held still while the arms keep going"
        env.step(np.concatenate(expert.step()))
        free = env.world.bracket_pose()[0]
        start = env.start_pose[0]
        stay = np.concatenate([expert.relay.joints, [1.0, 1.0]])  # arms keep their place
        env.pull_back(steps=20, stiffness=600.0)
        for _ in range(20):
            last = env.step(stay)
        assert np.linalg.norm(env.world.bracket_pose()[0] - start) < np.linalg.norm(free - start)
        assert not env._timers, "disturbances end after their steps"
        assert np.isfinite(last.observation["observation.wrench"]).all()
        clean = env.world.observe()
        env.offset_readings(wrench=np.full(12, 5.0), joints=np.full(14, 0.1))
        shifted = env.world.observe()
        np.testing.assert_allclose(shifted["wrench"], clean["wrench"] + 5.0, atol=1e-9)
        np.testing.assert_allclose(shifted["joints"], clean["joints"] + 0.1, atol=1e-9)
    finally:
        env.close()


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
