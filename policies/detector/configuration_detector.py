"""The object detector (tabletop and describe scenes): every hyper-parameter with its default and a
one-line reason."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.policy import PolicyConfig, config_field, one_of

IMAGE = "observation.images.overview"
LABEL_SETS = ("tabletop", "describe")
LABELS = "annotation.objects"  # per slot: class id (0 = empty), ymin, xmin, ymax, xmax (normalized)


@dataclass
class DetectorConfig(PolicyConfig):
    type: ClassVar[str] = "detector"
    input_features: list[str] = field(default_factory=lambda: [IMAGE])
    output_features: list[str] = field(default_factory=lambda: [LABELS])
    # the label set: tabletop (20 bowls, 3 cups) or describe (10 objects)
    classes: str = config_field("tabletop", check=one_of(LABEL_SETS))
    num_classes: int = 23  # the research's classes: 20 bowls and 3 cups
    slots: int = 6  # ground-truth objects per frame (the suite's fixed layout)
    channels: list[int] = field(default_factory=lambda: [16, 32, 64])  # backbone widths at strides 2, 4, 8
    feature_dim: int = 64  # width of the stride-4 map: each detection's region feature
    head_dim: int = 32  # hidden width of each head's 3x3 layer (the heads are most of the compute)
    top_k: int = 6  # detections returned per image (the research's 6; the captioner asks for more)
    score_threshold: float = 0.5  # the research zeroed a detection's class below this score
    size_weight: float = 5.0  # L1 on the box size (normalized units) against the heatmap's focal loss
    offset_weight: float = 1.0  # L1 on the sub-cell centre offset
    frame_stride: int = 1  # every frame of `subtask=views` scenes differs; 5 suits demonstrations
    flip: float = 0.5  # probability of a horizontal flip per training image (boxes flipped with it)
    jitter: float = 0.3  # training images' brightness and contrast scale by U(1 - j, 1 + j) ...
    colour_jitter: float = 0.08  # ... and each channel's gain by U(1 - c, 1 + c): lighting varies
    steps: int = 2500  # on 1,200 view scenes (28,800 frames: 1.4 epochs), cosine to 0: see the README
    batch_size: int = 16
    lr: float = 1e-3
    lr_schedule: str = "cosine"
    weight_decay: float = 1e-4
    eval_every: int = 250
    suite_defaults: ClassVar[dict[str, dict[str, str]]] = {
        "describe": {"classes": "describe", "num_classes": "10", "slots": "5"}
    }


def class_names(classes: str, count: int) -> list[str]:
    """Names for class ids 1..`count` of a label set (ids beyond it, in a detector trained on other
    labels, are named by number)."""
    if classes == "tabletop":
        from mmhub.envs.tabletop.objects import CLASSES

        names = [k.name for k in CLASSES]
    else:
        from mmhub.envs.describe.language import OBJECTS

        names = list(OBJECTS)
    return [names[i] if i < len(names) else f"class {i + 1}" for i in range(count)]
