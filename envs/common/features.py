"""Schema features every dual-UR5e suite records the same way: joints and the fingertip tactile array.

Pure declarations (no simulator import), so a suite's schema can be read without MuJoCo.
"""

from __future__ import annotations

from mmhub.schema import Feature

ARMS = ("left", "right")  # robot0 stands at -y, robot1 at +y
TAXEL_ROWS, TAXEL_COLS = 7, 4  # along the finger, across it
TAXELS = TAXEL_ROWS * TAXEL_COLS

ARM_JOINTS = tuple(
    f"{a}_{j}"
    for a in ARMS
    for j in ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")
)
JOINT_NAMES = ARM_JOINTS + tuple(f"{a}_gripper_opening" for a in ARMS)
POSE = ("x", "y", "z", "qw", "qx", "qy", "qz")
WRENCH = tuple(f"{a}_{c}" for a in ARMS for c in ("fx", "fy", "fz", "tx", "ty", "tz"))
TACTILE = tuple(f"{pad}_taxel_{i}" for pad in ("pad_a", "pad_b") for i in range(TAXELS)) + (
    "pad_a_dynamic",
    "pad_b_dynamic",
)


def other_arm(arm: str) -> str:
    """The arm that is not `arm`."""
    return next(a for a in ARMS if a != arm)


def joint_features() -> tuple[Feature, Feature]:
    """`observation.state` (LeRobot's default input) and `observation.joints`: the same 14 values."""
    meaning = "12 arm joint positions (rad, left arm then right), then both gripper openings (m)"
    return (
        Feature(
            "observation.state",
            "float32",
            (14,),
            JOINT_NAMES,
            "= observation.joints (LeRobot's default input)",
        ),
        Feature("observation.joints", "float32", (14,), JOINT_NAMES, meaning),
    )


def tactile_feature(arms: tuple[str, ...] = ("left",)) -> Feature:
    """The fingertip arrays of `arms`' grippers (the suites where one arm grasps record the left's)."""
    names = TACTILE if arms == ("left",) else tuple(f"{a}_{n}" for a in arms for n in TACTILE)
    whose = " and ".join(arms) + (" gripper" if len(arms) == 1 else " grippers")
    return Feature(
        "observation.tactile",
        "float32",
        (len(names),),
        names,
        f"{whose}: 4x7 static taxels per pad (N), then one dynamic channel per pad",
    )
