import numpy as np
import pytest
from conftest import ALL_MODALITIES, make_frame

from mmhub.schema import Feature, FrameError


def test_valid_frame_passes_unchanged():
    frame = make_frame(ALL_MODALITIES, np.random.default_rng(0))
    checked = ALL_MODALITIES.validate_frame(frame, "frame 0")
    assert checked["task"] == "insert the bracket"
    assert checked["observation.wrench"] is frame["observation.wrench"]


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("observation.wrench", np.zeros(12, dtype=np.float64), "dtype float64, expected float32"),
        ("observation.tactile", np.zeros(57, dtype=np.float32), r"shape \(57,\), expected \(58,\)"),
        ("observation.tcp", np.full(14, np.nan, dtype=np.float32), "non-finite values"),
        ("observation.images.agentview", np.zeros((32, 48, 3), dtype=np.float32), "expected uint8"),
        ("observation.joints", [0.0] * 14, "must be a numpy array"),
    ],
)
def test_bad_frames_name_feature_and_frame(key, value, message):
    frame = make_frame(ALL_MODALITIES, np.random.default_rng(0))
    frame[key] = value
    with pytest.raises(FrameError, match=rf"episode 3, frame 7: {key}.*{message}"):
        ALL_MODALITIES.validate_frame(frame, "episode 3, frame 7")


def test_missing_unknown_and_textless_frames_are_refused():
    frame = make_frame(ALL_MODALITIES, np.random.default_rng(0))
    with pytest.raises(FrameError, match="missing features"):
        ALL_MODALITIES.validate_frame({k: v for k, v in frame.items() if k != "action"}, "f")
    with pytest.raises(FrameError, match="not in the all_modalities schema"):
        ALL_MODALITIES.validate_frame({**frame, "observation.extra": np.zeros(1)}, "f")
    with pytest.raises(FrameError, match="task must be a non-empty string"):
        ALL_MODALITIES.validate_frame({**frame, "task": ""}, "f")


def test_schema_declarations_are_checked():
    with pytest.raises(ValueError, match="reserved"):
        Feature("timestamp", "float32", (1,))
    with pytest.raises(ValueError, match="free text belongs in the per-frame `task`"):
        Feature("observation.text", "string", (1,))
    with pytest.raises(ValueError, match="3 names for shape"):
        Feature("observation.state", "float32", (2,), ("a", "b", "c"))
    with pytest.raises(ValueError, match="images must be"):
        Feature("observation.images.depth", "video", (32, 32, 1))


def test_lerobot_features_carry_dtype_shape_names():
    features = ALL_MODALITIES.lerobot_features()
    assert features["observation.tactile"] == {
        "dtype": "float32",
        "shape": (58,),
        "names": [f"t{i}" for i in range(58)],
    }
    assert features["observation.images.agentview"]["names"] == ["height", "width", "channels"]
