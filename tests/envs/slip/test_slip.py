"""The slip suite: grip model, slipping and stopping, tactile that sees the angle, data, calibration."""

import json

import numpy as np
import pytest
from conftest import file_bytes
from mmhub.envs import get_suite, make_env
from mmhub.envs.slip.env import run_slip
from mmhub.envs.slip.objects import OBJECTS, get_object, read_calibration
from mmhub.envs.slip.suite import TOLERANCE
from mmhub.envs.slip.world import FULL_GRIP, squeeze

from mmhub.collect import collect
from mmhub.datasets import open_lerobot
from mmhub.datasets.recorder import read_episode_info
from mmhub.datasets.validation import validate_dataset

FAST_OBJECT = 5  # the marker passes 90 degrees in about 2 s at its loosening


def test_squeeze_falls_with_each_unit_opened_and_soft_objects_keep_more():
    rigid = [squeeze(255 - k, deformable=False) for k in range(17)]
    soft = [squeeze(255 - k, deformable=True) for k in range(17)]
    assert rigid[0] == soft[0] == FULL_GRIP
    assert all(a > b for a, b in zip(rigid[:15], rigid[1:15], strict=False))
    assert rigid[15] == 0.0, "15 units relieve the rigid skin completely"
    assert all(s >= r for s, r in zip(soft, rigid, strict=True))
    assert squeeze(300, deformable=False) == FULL_GRIP, "commands beyond 255 are a full grasp"


def test_calibration_covers_every_object_within_the_research_range():
    calibration = read_calibration()
    assert sorted(calibration) == [o.index for o in OBJECTS]
    assert all(0 <= units <= 15 for units in calibration.values())
    assert calibration[1] < calibration[2], "the 519 g object needs less loosening than the 99 g one"


def test_full_grasp_holds_and_loosened_grip_slips_past_90_degrees():
    env = make_env("slip", object=FAST_OBJECT)
    try:
        obs = env.reset(0)
        assert env.world.held()
        assert abs(float(obs["annotation.object_angle"][0])) < 4, "grasped upright"
        assert env.world.grip_force == pytest.approx(FULL_GRIP, rel=1e-3), "after the full grasp"
        for _ in range(100):  # full grasp: the slope tilts the object by 10 degrees, no slip
            env.step(np.array([255.0]))
        assert 8 < env.world.angle < 13
        _, actions, seconds = run_slip(env, seed=0, until_deg=90, seconds=7)
        assert seconds is not None and seconds < 7, "the calibrated loosening slips past 90 within 7 s"
        assert all(a[0] == env.loosened_command for a in actions)
        assert env.world.grip_force == pytest.approx(squeeze(env.loosened_command, False), rel=0.01)
        assert env.world.held(), "rotational slip, not a fall"
    finally:
        env.close()


def test_closing_stops_the_object_near_where_it_closed():
    env = make_env("slip", object=FAST_OBJECT, target=70)
    try:
        env.reset(0)
        done, closed = False, False
        while not done:
            closed = closed or env.world.angle >= 62
            result = env.step(np.array([255.0 if closed else env.loosened_command]))
            done = result.done
        assert env.closed_at is not None and env.world.held()
        assert 62 <= result.info["angle"] <= 70 + TOLERANCE, "the full grasp stops the slip within degrees"
        assert env.success() == (abs(result.info["angle"] - 70) <= TOLERANCE)
        tilt = result.info["angle"] - result.info["angle_in_gripper"]
        assert tilt == pytest.approx(10, abs=0.5), "relative to the gripper: minus its 10-degree slope"
    finally:
        env.close()


@pytest.fixture(scope="module")
def slip_to_100():
    """The fast object's observations from the loosened grasp until it passes 100 degrees."""
    env = make_env("slip", object=FAST_OBJECT)
    try:
        observations, _, _ = run_slip(env, seed=1, until_deg=100, seconds=7)
    finally:
        env.close()
    return observations


def test_tactile_image_turns_with_the_object(slip_to_100):
    observations = slip_to_100
    angles = np.array([o["annotation.object_angle"][0] for o in observations])
    taxels = np.array([o["observation.tactile"][:28].reshape(7, 4) for o in observations])
    early, late = taxels[np.argmin(np.abs(angles - 15))], taxels[np.argmin(np.abs(angles - 80))]
    assert early.sum() > 0 and late.sum() > 0, "the pad touches the object throughout"
    spread = [np.abs(np.diff(t, axis=0)).sum() / t.sum() for t in (early, late)]  # along vs across the pad
    assert abs(spread[0] - spread[1]) > 0.05, "the contact line's orientation shows on the taxels"
    assert np.abs(np.array([o["observation.tactile"][56:] for o in observations])).max() > 0


def test_wrist_wrench_is_tared_after_the_lift_and_feels_the_object_turn(slip_to_100):
    observations = slip_to_100
    angles = np.array([o["annotation.object_angle"][0] for o in observations])
    wrench = np.array([o["observation.wrench"] for o in observations])
    assert wrench.shape[1] == 6
    np.testing.assert_allclose(wrench[0], 0.0, atol=1e-6)
    early, late = wrench[np.argmin(np.abs(angles - 15))], wrench[np.argmin(np.abs(angles - 95))]
    assert np.linalg.norm(late[:3] - early[:3]) > 0.1, "the object's weight swings forward of the grip"


def test_dynamic_variant_slips_from_accelerating_the_gripper():
    static = make_env("slip", object=FAST_OBJECT)
    dynamic = make_env("slip", object=FAST_OBJECT, dynamic=True)
    try:
        assert dynamic.loosening == static.loosening
        _, _, by_gravity = run_slip(static, seed=0, until_deg=60, seconds=4)
        _, _, jerked = run_slip(dynamic, seed=0, until_deg=60, seconds=4)
        assert jerked < 0.7 * by_gravity, "jerking the gripper back starts the slip sooner"
        assert dynamic.world.held()
        assert dynamic.world.hold_pose[0][1] - dynamic.world.tcp_pose("left")[0][1] > 0.08
    finally:
        static.close()
        dynamic.close()


@pytest.mark.parametrize(
    "options, message",
    [
        ({"object": 11}, "slip object must be 1..10"),
        ({"object": "rod"}, "must be a number"),
        ({"target": 190}, "between 0 and 180"),
        ({"dynamic": "sometimes"}, "dynamic must be true or false"),
        ({"speed": 2}, "slip environments take"),
    ],
)
def test_bad_options_are_refused_by_name(options, message):
    with pytest.raises(ValueError, match=message):
        get_suite("slip").make_env(**options)


def test_bad_action_is_refused():
    env = make_env("slip", object=FAST_OBJECT)
    try:
        env.reset(0)
        with pytest.raises(ValueError, match="one finite gripper command"):
            env.step(np.array([255.0, 0.0]))
        with pytest.raises(ValueError, match="one finite gripper command"):
            env.step(np.array([np.nan]))
    finally:
        env.close()


def test_rollout_conditions_cover_the_research_objects_unless_one_is_named():
    suite = get_suite("slip")
    assert [c["object"] for c in suite.rollout_conditions({"target": 90})] == list(range(1, 9))
    assert suite.rollout_conditions({"object": "3"}) == [{"object": "3"}]


@pytest.mark.slow
def test_collect_writes_a_slip_dataset_with_object_metadata_and_a_card(tmp_path):
    root = collect(
        "slip", 2, tmp_path / "slip", workers=2, options={"object": str(FAST_OBJECT)}, progress=False
    )
    info = read_episode_info(root)
    assert [e["object"] for e in info] == [FAST_OBJECT, FAST_OBJECT]
    obj = get_object(FAST_OBJECT)
    assert info[0]["mass_g"] == obj.mass_g and info[0]["deformable"] is obj.deformable
    assert all(e["expert_success"] for e in info)
    card = (root / "README.md").read_text()
    assert "**object_name**: marker: 2" in card and "# local/slip" in card
    dataset = open_lerobot(root)
    frame = dataset[len(dataset) - 1]
    assert tuple(frame["observation.tactile"].shape) == (58,)
    assert tuple(frame["observation.joints"].shape) == (14,)
    assert float(frame["annotation.object_angle"]) > 170, "a demonstration ends hanging down"
    assert dataset.meta.fps == 100
    stored = json.loads((root / "meta" / "info.json").read_text())["features"]
    assert stored["annotation.object_angle"]["names"] == ["angle_deg"]


@pytest.mark.slow
def test_grasp_camera_records_a_view_of_the_turning_object_and_the_dataset_keeps_its_features(tmp_path):
    root = collect(
        "slip",
        1,
        tmp_path / "cam",
        workers=1,
        options={"object": str(FAST_OBJECT), "grasp_camera": "true"},
        progress=False,
    )
    assert validate_dataset(root) == []
    dataset = open_lerobot(root)
    first, last = (
        dataset[0]["observation.images.grasp"],
        dataset[len(dataset) - 1]["observation.images.grasp"],
    )
    assert tuple(first.shape) == (3, 64, 64)
    assert float((first - last).abs().mean()) > 0.01, "upright at the start, hanging down at the end"
    before = file_bytes(root)
    with pytest.raises(ValueError, match="keeps one set of features"):
        collect("slip", 2, root, append=True, options={"object": str(FAST_OBJECT)}, progress=False)
    assert file_bytes(root) == before
