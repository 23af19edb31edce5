"""The describe world: scenes paint and place the objects, the jar's lid unscrews and only then
lifts off, the twist expert does it with either arm."""

import numpy as np
import pytest
from mmhub.envs.common.world import TABLE_TOP
from mmhub.envs.describe.expert import DescribeExpert
from mmhub.envs.describe.models import THREAD_LENGTH
from mmhub.envs.describe.objects import HELD, RGBA, SHAPES
from mmhub.envs.describe.world import DescribeWorld, Placement
from mmhub.envs.tabletop.world import HIDDEN_GROUP


@pytest.fixture(scope="module")
def world():
    world = DescribeWorld()
    yield world
    world.close()


def jar_scene(world, seed=0):
    world.start(seed)
    world.set_scene([Placement("jar", "green", (0.0, 0.0)), Placement("mug", "orange", (0.1, 0.2))], "mug")
    world.set_ready()


def settle(world, steps):
    joints = np.concatenate([world.arm_joints(a) for a in ("left", "right")])
    for _ in range(steps):
        world.act(joints, np.array([-1.0, -1.0]))


def test_a_scene_paints_its_objects_and_parks_the_rest(world):
    jar_scene(world)
    m = world.mj_model
    assert np.allclose(m.geom_rgba[world.object_geoms["mug"]], RGBA["orange"])
    assert np.allclose(m.geom_rgba[world.object_geoms["jar"]], RGBA["green"])
    for parked in ("cup", "saucepan", "saucepan_lid"):
        geoms = world.object_geoms[parked]
        assert (m.geom_group[geoms] == HIDDEN_GROUP).all() and (m.geom_contype[geoms] == 0).all(), parked
        assert world.object_position(parked)[2] < TABLE_TOP[2]
    settle(world, 10)
    mug = world.object_position("mug")
    assert abs(mug[2] - (TABLE_TOP[2] + SHAPES["mug"].height / 2)) < 0.01, "upright on the table"
    balls = world.mj_data.xpos[world.ball_ids]
    assert (np.linalg.norm(balls[:, :2] - mug[:2], axis=1) < SHAPES["mug"].radius).all(), (
        "poured from the mug"
    )


def test_the_thread_holds_the_lid_until_it_is_turned(world):
    jar_scene(world)
    lid = world.body_id["jar_lid"]
    world.push("pull", lid, lambda m, d: np.array([0.0, 0.0, 2.0, 0.0, 0.0, 0.0]))  # 4x the lid's weight
    settle(world, 20)
    world.push("pull", lid, None)
    assert world.lid_height() < 0.001 and world.thread_engaged(), "a screwed lid does not pull off"


@pytest.mark.parametrize("holder", ["left", "right"])
def test_the_twist_expert_unscrews_the_lid_and_lifts_it_off(world, holder):
    jar_scene(world)
    start = world.object_position("jar")
    for joints, grips in DescribeExpert(world, np.random.default_rng(1)).twist(holder):
        world.act(joints, grips)
    assert world.lid_turned() > 2 * np.pi and not world.thread_engaged()
    assert world.lid_height() > THREAD_LENGTH + 0.05, "lifted off"
    jar_pos, jar_mat = world.object_pose("jar")
    assert np.linalg.norm(jar_pos - start) < 0.02, "the holder kept the jar where it stood"
    assert abs(np.degrees(np.arctan2(jar_mat[1, 0], jar_mat[0, 0]))) < 10, "and did not let it turn"


@pytest.mark.parametrize("arm, xy", [("left", (0.0, 0.05)), ("right", (0.05, 0.0))])
def test_the_open_expert_puts_the_saucepan_lid_down_beside_the_pan(world, arm, xy):
    world.start(0)
    world.set_scene([Placement("saucepan", "blue", xy)])
    world.set_ready()
    for joints, grips in DescribeExpert(world, np.random.default_rng(2)).open(arm):
        world.act(joints, grips)
    settle(world, 10)
    lid, pan = world.object_position("saucepan_lid"), world.object_position("saucepan")
    assert np.linalg.norm(lid[:2] - pan[:2]) > 0.15, "off the pan"
    assert np.linalg.norm(lid[:2] - world.base_xy(arm)) < np.linalg.norm(pan[:2] - world.base_xy(arm)), (
        "its side"
    )
    assert lid[2] < TABLE_TOP[2] + 0.01, "down on the table"
    assert world.object_pose("saucepan_lid")[1][2, 2] > 0.99, "flat, knob up"


def place_and_ready(world, kind, xy, yaw=0.4):
    world.start(0)
    world.set_scene([Placement(kind, "red", xy, yaw)])
    world.set_ready()


@pytest.mark.parametrize("kind", HELD)
def test_the_pick_expert_lifts_every_held_object(world, kind):
    arm, xy = ("left", (0.1, -0.15)) if HELD.index(kind) % 2 else ("right", (-0.1, 0.15))
    place_and_ready(world, kind, xy)
    for joints, grips in DescribeExpert(world, np.random.default_rng(3)).pick(arm, kind):
        world.act(joints, grips)
    assert world.object_position(kind)[2] - SHAPES[kind].height / 2 > TABLE_TOP[2] + 0.1
    assert world.gripper_opening(arm) > 0.02, "in the closed gripper"


@pytest.mark.parametrize("giver, kind", [("left", "cup"), ("right", "bottle")])
def test_the_exchange_expert_hands_an_object_over(world, giver, kind):
    taker = "right" if giver == "left" else "left"
    place_and_ready(world, kind, (0.05, -0.15) if giver == "left" else (-0.05, 0.15))
    for joints, grips in DescribeExpert(world, np.random.default_rng(3)).exchange(giver, kind):
        world.act(joints, grips)
    position = world.object_position(kind)
    assert position[2] > TABLE_TOP[2] + 0.15, "still in the air"
    assert world.gripper_opening(taker) > 0.02 and world.gripper_opening(giver) > 0.1, "the taker holds it"
    assert np.linalg.norm(position[:2] - world.base_xy(taker)) < np.linalg.norm(
        position[:2] - world.base_xy(giver)
    )


@pytest.mark.parametrize(
    "arm, kind, xy, bowl, bowl_xy, amount",
    [
        ("left", "mug", (-0.1, 0.04), "square bowl", (0.15, -0.05), "everything"),
        ("right", "jar", (-0.1, -0.04), "round bowl", (0.15, 0.0), "little"),
    ],
)
def test_the_pour_expert_pours_into_the_bowl(world, arm, kind, xy, bowl, bowl_xy, amount):
    world.start(0)
    world.set_scene([Placement(kind, "red", xy, 0.0), Placement(bowl, "blue", bowl_xy)], pour_from=kind)
    world.set_ready()
    assert world.balls_inside(kind).all() and world.balls_left(kind) == 0
    for joints, grips in DescribeExpert(world, np.random.default_rng(3)).pour(arm, kind, bowl, amount):
        world.act(joints, grips)
    poured = int(world.balls_inside(bowl).sum())
    assert poured == len(world.ball_ids) if amount == "everything" else 0 < poured < len(world.ball_ids)
