"""The dual-UR5e world: grippers that really close, F/T zeroing, tactile arrays, seeded resets."""

import numpy as np
import pytest
from mmhub.envs.common.tactile import GripperTactile
from mmhub.envs.common.world import ARMS, GRIPPER_CLOSED, GRIPPER_OPEN, DualArmWorld
from mmhub.envs.insertion.world import InsertionWorld, spring


@pytest.fixture(scope="module")
def bare_world():
    world = DualArmWorld()
    yield world
    world.close()


@pytest.fixture(scope="module")
def world():
    world = InsertionWorld(cameras={"agentview": (48, 64)})
    yield world
    world.close()


def test_each_gripper_closes_on_nothing(bare_world):
    """A MuJoCo that breaks the Robotiq linkage (3.8+ leaves ~64 mm) must fail here, loudly."""
    bare_world.start(0)
    joints = np.concatenate([bare_world.arm_joints(a) for a in ARMS])
    opened = [bare_world.gripper_opening(a) for a in ARMS]
    for _ in range(20):
        bare_world.act(joints, np.full(2, GRIPPER_CLOSED))
    closed = [bare_world.gripper_opening(a) for a in ARMS]
    for _ in range(20):
        bare_world.act(joints, np.full(2, GRIPPER_OPEN))
    reopened = [bare_world.gripper_opening(a) for a in ARMS]
    for arm, o, c, r in zip(ARMS, opened, closed, reopened, strict=True):
        assert o > 0.08, f"{arm} gripper starts open"
        assert c < 0.02, f"{arm} gripper closed to a {c * 1000:.1f} mm gap; expected under 20 mm"
        assert r > 0.08, f"{arm} gripper reopens"


def test_start_grasps_and_lifts_the_bracket_and_zeroes_the_sensors(world):
    world.start(3)
    pos, _ = world.bracket_pose()
    assert pos[2] > 0.85, "the bracket hangs between the grippers above the pegs"
    held = [world.gripper_opening(a) for a in ARMS]
    assert all(0.02 < g < 0.035 for g in held), f"fingers close on the 30 mm handles: {held}"
    reading = world.observe()
    assert np.abs(reading["wrench"]).max() < 1.0, "F/T zeroed with the load hanging"
    raw = world.raw_wrench()
    assert np.linalg.norm(raw[:3]) > 2.0, "unzeroed, the sensor carries gripper and bracket weight"
    assert reading["tactile"][:56].sum() > 1.0, "the left pads feel the handle"


def test_seeded_start_is_reproducible_and_varies_with_variation():
    world = InsertionWorld(variation=True)
    try:
        starts = []
        for seed in (5, 5, 6):
            world.start(seed)
            starts.append(world.bracket_state())
    finally:
        world.close()
    np.testing.assert_allclose(starts[0], starts[1], atol=1e-9)
    assert np.abs(starts[0][:2] - starts[2][:2]).max() > 1e-3
    assert np.all(np.abs(starts[2][:2] - np.array([-0.08, 0.0])) < 0.035)


def test_an_external_push_shows_in_the_wrench_and_tactile_dynamic_channel(world):
    world.start(1)
    pos, mat = world.bracket_pose()
    joints = world.start_joints
    quiet = world.observe()["tactile"][56:].copy()
    world.push("test", world.bracket_body, spring(world.bracket_body, pos + [0, 0, -0.05], mat, 200.0, 0.0))
    for _ in range(4):
        world.act(joints, np.full(2, GRIPPER_CLOSED))
    pushed = world.wrench_world()
    world.push("test", world.bracket_body, None)
    assert pushed[2] + pushed[8] > 3.0, "pressing the bracket down loads both wrists downward"
    assert np.abs(world.observe()["tactile"][56:]).max() > np.abs(quiet).max()


def test_pad_array_spreads_one_contact_over_its_neighbourhood(world):
    world.start(2)
    tactile = GripperTactile(world.mj_model, world.pad_geoms["left"], world.control_timestep)
    values = tactile.read(world.mj_model, world.mj_data)
    assert values.shape == (58,)
    pads = values[:56].reshape(2, 7, 4)
    assert (pads >= 0).all() and pads.sum() > 0
    assert (pads > 1e-3).sum() < pads.size, "a contact loads the taxels near it, not the whole pad"


def test_cameras_render_the_scene(world):
    world.start(0)
    image = world.render("agentview")
    assert image.shape == (48, 64, 3) and image.dtype == np.uint8
    orange = (image[..., 0] > 180) & (image[..., 1] > 80) & (image[..., 1] < 180) & (image[..., 2] < 80)
    assert orange.sum() > 10, "the orange bracket is visible in the overview camera"


def test_unknown_camera_is_refused():
    with pytest.raises(ValueError, match="unknown camera"):
        DualArmWorld(cameras={"ceiling": (32, 32)})
