"""The describe suite: a collection balances tasks and arms, the held-out pairs are refused in
training data, the recorded episode carries its description, features and images, and the
success predicates read what happened."""

import numpy as np
import pytest
from mmhub.envs import get_suite
from mmhub.envs.describe.language import (
    FEATURE_SLOTS,
    HELD_OUT,
    TASKS,
    feature_codes,
    feature_values,
    parse,
)
from mmhub.envs.describe.scene import sample_scene

from mmhub.suite import OptionError

BASES = {"left": np.array([0.0, -0.56]), "right": np.array([0.0, 0.56])}


@pytest.fixture(scope="module")
def suite():
    return get_suite("describe")


def test_a_collection_balances_the_tasks_and_the_arms(suite):
    jobs = [suite.episode_job(0, i, {})[1] for i in range(20)]
    assert [j["task"] for j in jobs] == list(TASKS) * 4
    assert [j["agent"] for j in jobs] == (["left"] * 5 + ["right"] * 5) * 2
    held_out = [suite.episode_job(0, i, {"pairs": "held_out"})[1]["task"] for i in range(4)]
    assert held_out == list(HELD_OUT) * 2
    fixed = suite.episode_job(0, 3, {"task": "open", "agent": "right"})[1]
    assert fixed == {}, "options that name a task and an arm are kept"


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"task": "pour", "object": "jar"}, "jar in pour is held out of training data"),
        ({"task": "exchange", "object": "glass"}, "glass in exchange is held out"),
        ({"task": "pick", "pairs": "held_out"}, "held_out has only"),
        ({"task": "twist", "object": "cup"}, "twist acts on"),
        ({"object": "cup"}, "needs one task"),
        ({"rotate": "60"}, "rotate must be within 0-45"),
        ({"task": "wave"}, "unknown task 'wave'"),
    ],
)
def test_bad_options_are_refused_by_name(suite, options, message):
    with pytest.raises(OptionError, match=message):
        suite.options(options, "collect")


def test_the_held_out_pairs_are_the_only_test_pairs(suite):
    assert suite.options({"task": "pour", "object": "jar", "pairs": "held_out"}).object == "jar"
    with pytest.raises(OptionError, match=r"pour tests \(pairs=held_out\) on"):
        suite.options({"task": "pour", "object": "cup", "pairs": "held_out"})


def test_feature_codes_round_trip_for_every_task():
    rng = np.random.default_rng(0)
    for task in TASKS:
        plan = sample_scene(rng, task, "right", BASES)
        features = {**plan.features, "action": task}
        codes = feature_codes(features)
        assert codes.shape == (len(FEATURE_SLOTS),) and codes.dtype == np.int64
        assert feature_values(codes) == features
        assert (codes == -1).sum() == len(FEATURE_SLOTS) - len(features)


def test_rotate_turns_the_acted_object_and_keeps_the_layout():
    square = sample_scene(np.random.default_rng(5), "pick", "left", BASES)
    turned = sample_scene(np.random.default_rng(5), "pick", "left", BASES, rotate=45)
    assert [p.xy for p in square.placements] == [p.xy for p in turned.placements]
    change = abs(turned.placements[0].yaw - square.placements[0].yaw)
    assert 0 < change <= np.radians(45)


@pytest.mark.slow
def test_collect_writes_described_episodes_stock_lerobot_opens(tmp_path):
    from mmhub.collect import collect
    from mmhub.datasets import open_lerobot, read_episode_info

    root = collect("describe", 2, tmp_path / "ds", workers=1, progress=False)
    info = read_episode_info(root)
    assert [(e["task"], e["agent"]) for e in info] == [("pick", "left"), ("pour", "left")]
    assert all(e["expert_success"] and not e["held_out"] for e in info), [e["outcome"] for e in info]
    dataset = open_lerobot(root)
    first, last = dataset[0], dataset[int(dataset.meta.episodes["length"][0]) - 1]
    assert first["observation.images.overview"].shape == (3, 144, 256)
    assert first["observation.state"].shape == (14,) and first["action"].shape == (14,)
    moved = (first["observation.images.overview"] - last["observation.images.overview"]).abs().mean()
    assert moved > 0.005, "the post-action image shows what the pick changed"
    description = parse(first["task"])
    assert description is not None and description.task == "pick"
    assert description.features == info[0]["features"]
    assert feature_values(first["annotation.features"].numpy()) == info[0]["features"]
    classes = first["annotation.objects"].numpy().reshape(-1, 5)[:, 0]
    assert classes[0] > 0 and (classes[len(info[0]["objects"]) :] == 0).all()


@pytest.mark.slow
def test_a_pick_that_drops_its_object_fails(suite):
    """The predicate reads the world, not the plan: the same pick with the gripper opened at the
    end leaves the object on the table."""
    env = suite.make_env(task="pick", agent="right")
    try:
        env.reset(7)
        steps = list(env.expert_plan())
        for joints, grips in steps:
            env.step(np.concatenate([joints, grips]))
        assert env.success(), env.outcome()
        joints, grips = steps[-1]
        for _ in range(30):
            env.step(np.concatenate([joints, [-1.0, -1.0]]))
        result = env.outcome()
        assert not result.success and not result.measures["held"]
    finally:
        env.close()


def _expert_trace(env, seed: int, **settings) -> tuple[np.ndarray, np.ndarray]:
    env.configure(**settings)
    env.reset(seed)
    actions, states = [], []
    for joints, grips in env.expert_plan():
        action = np.concatenate([joints, grips])
        actions.append(action)
        states.append(env.step(action).observation["observation.environment_state"])
    return np.stack(actions), np.stack(states)


@pytest.mark.slow
def test_a_reused_env_records_what_a_fresh_one_does(suite):
    """Workers keep one env across tasks (`cached_env`): a scene must not depend on the one before,
    even when that one unscrewed the jar's lid, poured balls or lifted the saucepan's lid."""
    fresh = suite.make_env()
    try:
        expected = _expert_trace(fresh, 3, task="exchange", agent="left")
    finally:
        fresh.close()
    reused = suite.make_env()
    try:
        _expert_trace(reused, 5, task="twist", agent="right")
        _expert_trace(reused, 6, task="pour", agent="left", lighting="random")
        actions, states = _expert_trace(reused, 3, task="exchange", agent="left")
    finally:
        reused.close()
    np.testing.assert_array_equal(actions, expected[0])
    np.testing.assert_array_equal(states, expected[1])
