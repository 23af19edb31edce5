import numpy as np
import pytest
from mmhub.envs import get_suite, make_env
from mmhub.envs.tabletop.objects import BY_NAME, CORRIDOR, distance_to_approach, footprint, sample_scene
from mmhub.envs.tabletop.success import EpisodeEvents, pick_success, pour_outcome

from mmhub.suite import OptionError

TARGET, OTHER = "small_round_red_bowl", "large_square_blue_bowl"


def test_pick_needs_the_target_nearest_at_closing():
    events = EpisodeEvents(nearest_at_close="red_cup")
    assert pick_success("red_cup", held=True, lifted=True, events=events)
    assert not pick_success("red_cup", held=True, lifted=False, events=events)
    assert not pick_success("blue_cup", held=True, lifted=True, events=events)  # closed next to another


def test_a_pour_into_the_wrong_bowl_fails():
    left = np.array([True, True, True, True, False, False])
    holders = [TARGET, TARGET, TARGET, None, None, None]
    good = pour_outcome(TARGET, left, holders, EpisodeEvents(first_drop_bowl=TARGET))
    assert good.success and good.fraction_in_target == 0.75 and good.amount_delivered == "little"
    assert good.delivered_fraction == pytest.approx(4 / 6)
    wrong = pour_outcome(OTHER, left, holders, EpisodeEvents(first_drop_bowl=TARGET))
    assert not wrong.success and wrong.fraction_in_target == 0.0
    spilled = pour_outcome(
        TARGET, left, [TARGET, None, None, None, None, None], EpisodeEvents(first_drop_bowl=TARGET)
    )
    assert not spilled.success  # only 1 of 4 poured balls landed in a bowl
    everything = pour_outcome(TARGET, np.ones(6, bool), [TARGET] * 6, EpisodeEvents(first_drop_bowl=TARGET))
    assert everything.amount_delivered == "everything"


def test_scenes_are_seeded_hold_one_to_two_cups_and_two_to_four_bowls_without_overlap():
    base = np.array([0.0, -0.56])
    for seed in range(30):
        plan = sample_scene(np.random.default_rng(seed), base, np.zeros(2))
        assert plan == sample_scene(np.random.default_rng(seed), base, np.zeros(2))
        kinds = [k for k, _, _ in plan.objects]
        cups = [k for k in kinds if k.kind == "cup"]
        assert 1 <= len(cups) <= 2 and 2 <= len(kinds) - len(cups) <= 4 and len(set(kinds)) == len(kinds)
        assert plan.cup in cups and plan.bowl in kinds
        xy = np.array([p for _, p, _ in plan.objects])
        gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(len(xy))
        assert gaps.min() > 0.09  # two small footprints and the clearance
        assert np.abs(xy).max() < 0.4
        for cup, cup_xy, _ in plan.objects:  # nothing, the other cup included, in a cup's way
            for thing, thing_xy, _ in plan.objects:
                if cup.kind == "cup" and thing != cup:
                    clear = distance_to_approach(np.array(thing_xy), base, np.array(cup_xy))
                    assert clear >= footprint(thing) + CORRIDOR


def test_a_pour_whose_starting_pick_slipped_starts_from_a_redrawn_pick(monkeypatch):
    from mmhub.envs.tabletop import env as tabletop_env

    attempts = []

    def fake_reset(self, seed, attempt):
        attempts.append(attempt)
        return {"attempt": attempt}

    monkeypatch.setattr(tabletop_env.TabletopEnv, "_reset", fake_reset)
    monkeypatch.setattr(tabletop_env.TabletopEnv, "_held_and_lifted", lambda self: attempts[-1] == 1)
    env = object.__new__(tabletop_env.TabletopEnv)
    env.subtask = "pour"
    assert env.reset(seed=5) == {"attempt": 1} and attempts == [0, 1]
    attempts.clear()
    env.subtask = "pick"  # a pick episode keeps its own draw, slipped or not
    assert env.reset(seed=5) == {"attempt": 0} and attempts == [0]


def test_boxes_are_projected_from_the_geometry():
    env = make_env("tabletop", render=True)
    try:
        obs = env.reset(seed=2)
        world = env.world
        boxes = world.image_boxes((144, 256))
        assert len(boxes) == len(world.placements)
        slots = obs["annotation.objects"].reshape(6, 5)
        np.testing.assert_allclose(slots[: len(boxes)], np.array(boxes, dtype=np.float32), atol=1e-6)
        assert (slots[len(boxes) :] == 0).all()
        image = obs["observation.images.overview"].astype(float)
        height, width = image.shape[:2]
        for kind, (cls, ymin, xmin, ymax, xmax) in zip(world.kinds(), boxes, strict=True):
            assert cls == kind.class_id and 0 <= ymin < ymax <= 1 and 0 <= xmin < xmax <= 1
            # the object's colour dominates the middle of its box (it is really there, not the table)
            y, x = int((ymin + ymax) / 2 * height), int((xmin + xmax) / 2 * width)
            patch = image[max(y - 2, 0) : y + 3, max(x - 2, 0) : x + 3].reshape(-1, 3).mean(0)
            table = image[-3:, width // 2]
            assert np.abs(patch - table.mean(0)).sum() > 30, kind.name
        assert obs["annotation.target"][0] == [k.name for k in world.kinds()].index(env.target)
    finally:
        env.close()


def test_bad_options_and_actions_are_refused_by_name():
    with pytest.raises(OptionError, match="unknown lighting 'dim' for tabletop"):
        make_env("tabletop", lighting="dim")
    with pytest.raises(OptionError, match="unknown words 'secret'"):
        get_suite("tabletop").record_episode(0, words="secret")
    env = make_env("tabletop")
    try:
        env.reset(0)
        with pytest.raises(ValueError, match="7 finite values"):
            env.step(np.zeros(6))
        executed = env.executed_action(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.3]))
        assert executed[6] == 1.0 and np.allclose(executed[:6], [0.1, 0.2, 0.3, 0.4, 0.5, 0.6])  # closes
        assert env.executed_action(np.r_[np.zeros(6), -0.2])[6] == -1.0  # as the expert records it
    finally:
        env.close()


@pytest.mark.slow
def test_the_expert_pours_into_the_named_bowl_and_a_wrong_bowl_fails():
    from mmhub.envs.tabletop.expert import TabletopExpert

    results = {}
    for which in ("target", "other"):
        env = make_env("tabletop", subtask="pour")
        try:
            env.reset(seed=1)
            bowl = env.plan.bowl
            if which == "other":
                bowl = next(k for k in env.world.kinds() if k.kind == "bowl" and k != env.plan.bowl)
            expert = TabletopExpert(env.world, env.expert_rng)
            expert.joints = env.joints
            for joints, grip in expert.pour(env.plan.cup, bowl, "everything"):
                env.step(np.concatenate([joints, [grip]]))
            results[which] = (env.success(), env.info())
        finally:
            env.close()
    assert results["target"][0] and results["target"][1]["fraction_in_target"] > 0.5
    assert not results["other"][0] and results["other"][1]["fraction_in_target"] < 0.5
    # Dst: the first ball fell with the tcp over the target bowl, and away from it over the other
    assert results["target"][1]["target_distance"] < 0.1 < results["other"][1]["target_distance"]


@pytest.mark.slow
def test_a_fixed_turn_pour_delivers_by_its_turn_from_a_cup_of_any_fill():
    from mmhub.envs.tabletop.env import TabletopEnv, run_expert

    env = TabletopEnv(subtask="pour", balls_per_cup=9, ball_radius=0.006)
    try:
        env.reset(seed=1)
        cup = env.plan.cup.name
        assert len(env.world.balls(cup)) == 9 and env.world.balls_in_cup(cup).all()  # a pick kept them
        delivered = {}
        for turn in (45.0, 170.0):
            run_expert(env, 1, turn_deg=turn)
            delivered[turn] = env.info()["delivered_fraction"]
    finally:
        env.close()
    assert delivered[45.0] == 0.0 and delivered[170.0] >= 0.75


@pytest.mark.slow
def test_collect_writes_linked_pick_and_pour_episodes_stock_lerobot_opens(tmp_path):
    from mmhub.collect import collect
    from mmhub.datasets import open_lerobot, read_episode_info

    root = collect("tabletop", 2, tmp_path / "ds", workers=1, progress=False)
    info = read_episode_info(root)
    assert [e["subtask"] for e in info] == ["pick", "pour"]
    assert info[0]["scene_seed"] == info[1]["scene_seed"] and info[0]["objects"] == info[1]["objects"]
    assert info[0]["target"] == info[1]["cup"] and info[1]["target"] in info[1]["objects"]
    dataset = open_lerobot(root)
    frame = dataset[0]
    assert frame["observation.images.overview"].shape == (3, 144, 256)
    assert frame["observation.state"].shape == (7,) and frame["annotation.objects"].shape == (30,)
    assert "balls_left" not in frame  # a runtime key for scripted policies, not a feature
    tasks = {dataset[i]["task"] for i in (0, len(dataset) - 1)}
    assert len(tasks) == 2 and all(t.strip() for t in tasks)
    assert BY_NAME[info[1]["target"]].kind == "bowl"


@pytest.mark.slow
def test_a_reused_env_records_what_a_fresh_one_does():
    from mmhub.envs.tabletop.env import TabletopEnv, run_expert

    # collection workers keep their env (`cached_env`): a scene must not depend on the one before
    fresh = TabletopEnv(subtask="pick")
    expected = run_expert(fresh, 11)
    fresh.close()
    reused = TabletopEnv(subtask="pick")
    run_expert(reused, 12)
    observations, actions = run_expert(reused, 11)
    reused.close()
    assert len(actions) == len(expected[1])
    np.testing.assert_array_equal(np.stack(actions), np.stack(expected[1]))
    for got, want in zip(observations, expected[0], strict=True):
        for key in want:
            np.testing.assert_array_equal(np.asarray(got[key]), np.asarray(want[key]), err_msg=key)


def test_collection_pairs_pick_and_pour_per_scene_and_views_give_each_episode_a_scene():
    suite = get_suite("tabletop")
    jobs = [suite.episode_job(0, i, {}) for i in range(4)]
    assert [o["subtask"] for _, o in jobs] == ["pick", "pour", "pick", "pour"]
    assert jobs[0][0] == jobs[1][0] != jobs[2][0] == jobs[3][0]
    views = [suite.episode_job(0, i, {"subtask": "views"}) for i in range(3)]
    assert len({seed for seed, _ in views}) == 3 and all(o == {} for _, o in views)


@pytest.mark.slow
def test_views_pose_the_expert_plan_with_the_cup_carried_and_label_every_frame():
    from mmhub.envs.tabletop.views import VIEW_FRAMES

    suite = get_suite("tabletop")
    episode = suite.record_episode(5, subtask="views")
    assert len(episode.frames) == VIEW_FRAMES and episode.metadata["subtask"] == "views"
    cup = episode.metadata["objects"].index(episode.metadata["cup"])
    heights = [f["observation.environment_state"].reshape(6, 7)[cup, 2] for f in episode.frames]
    assert heights[0] < 0.9 < max(heights)  # on the table at the ready pose, lifted later
    for frame in episode.frames:
        boxes = frame["annotation.objects"].reshape(6, 5)
        real = boxes[boxes[:, 0] > 0]
        assert len(real) == len(episode.metadata["objects"])
        assert (real[:, 3] > real[:, 1]).all() and (real[:, 4] > real[:, 2]).all()
    assert episode.frames[0]["task"] != episode.frames[-1]["task"]  # the pick's, then the pour's
    with pytest.raises(OptionError, match="views"):
        suite.make_env(subtask="views")


def test_unused_cups_are_frozen_and_hidden_and_come_back_when_a_scene_uses_them():
    from mmhub.envs.tabletop.world import HIDDEN_GROUP, PARKED_JOINTS

    env = make_env("tabletop")
    try:
        world, seen = env.world, {}
        for seed in range(12):
            env.reset(seed)
            used = set(world.cups())
            start = {cup: world.object_pose(cup)[0] for cup in world.cup_models}
            for _ in range(3):
                env.step(np.concatenate([env.joints, [-1.0]]))
            for cup in world.cup_models:
                geoms = world.cup_geoms[cup]
                frozen = cup not in used
                assert (world.mj_model.geom_contype[geoms] == 0).all() == frozen, (seed, cup)
                assert (world.mj_model.geom_group[geoms] == HIDDEN_GROUP).all() == frozen, (seed, cup)
                if frozen:  # floats where it was parked: no gravity, nothing to touch
                    np.testing.assert_allclose(world.object_pose(cup)[0], start[cup], atol=1e-6)
                seen.setdefault(cup, set()).add(frozen)
            np.testing.assert_allclose(world.arm_joints(env.other), PARKED_JOINTS, atol=2e-3)
        assert all(states == {True, False} for states in seen.values())  # each cup was both
    finally:
        env.close()


def test_scores_are_the_research_columns():
    from mmhub.envs.tabletop.scoring import feature_row, table_row, task_scores

    pour = {"phase": "pour", "cup": "red_cup", "target": TARGET, "amount": "little", "features": "C"}
    rollouts = [
        (
            "pick",
            True,
            {"phase": "pick", "cup": "red_cup", "nearest_at_close": "red_cup", "target_distance": 0.01},
        ),
        ("pick", False, {"phase": "pick", "cup": "red_cup", "nearest_at_close": "blue_cup"}),
        (
            "pour",
            True,
            {
                **pour,
                "first_drop_bowl": TARGET,
                "fraction_in_target": 1.0,
                "amount_delivered": "little",
                "target_distance": 0.05,
            },
        ),
        (
            "pour",
            False,
            {**pour, "first_drop_bowl": OTHER, "fraction_in_target": 0.0, "amount_delivered": "everything"},
        ),
        ("sequence", False, {"phase": "pick", "cup": "red_cup", "nearest_at_close": None}),
    ]
    scores = task_scores(rollouts)
    assert (scores["Pick"], scores["Pour"], scores["Seq"]) == (0.5, 0.5, 0.0)
    assert scores["Dtc"] == pytest.approx(2 / 5)  # 3 picks (one in the sequence), 2 pours
    assert (scores["PIn"], scores["QDif"]) == (0.5, 0.5)
    assert scores["Dst"] == pytest.approx(3.0)  # cm, over the two sub-tasks that got that far
    assert table_row(scores) == ["0.50", "0.50", "0.00", "0.40", "0.50", "0.50", "3.00"]
    assert feature_row(scores)[1] == "0.50 (2)" and feature_row(scores)[0] == "-"


@pytest.mark.slow
def test_the_oracle_does_the_sequence_through_mmhub_eval(tmp_path):
    import json

    from mmhub.cli import main

    assert (
        main(
            [
                "eval",
                "oracle",
                "--env",
                "tabletop",
                "--episodes",
                "1",
                "--option",
                "subtask=sequence",
                "--out",
                str(tmp_path),
            ]
        )
        == 0
    )
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    assert metrics["tabletop"]["Seq"] == 1.0 and metrics["tabletop"]["Dtc"] == 1.0
    rollout = metrics["rollouts"][0]
    assert rollout["pick_success"] and rollout["phase"] == "pour"
    assert "| Pick | Pour | Seq | Dtc | PIn | QDif | Dst |" in (tmp_path / "report.md").read_text()
