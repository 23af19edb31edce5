"""A small CenterNet (Zhou et al., 2019) for the tabletop's 23 classes or the describe suite's 10
objects, trained here from scratch.

No package ships detection weights and nothing may be downloaded, so the detector learns from the
suite's own frames, whose labels (`annotation.objects`) are boxes projected from the simulator's
geometry. A three-stage convolutional backbone (strides 2, 4, 8; the last upsampled and fused
into the stride-4 map by a 1x1 convolution) feeds three heads per cell (a 3x3 layer each, then
1x1): a heatmap per class (focal loss), the box size and the sub-cell offset of the centre (L1).
Sized for two CPU cores: about 0.25 GMAC per 144x256 image. A detection is a local maximum of the
heatmap: class, score, box, and the stride-4 feature vector at its cell (the region feature the
captioner reads).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from mmhub.policy import Policy, Prediction

from .configuration_detector import IMAGE, LABELS, DetectorConfig
from .processor_detector import augment, focal_loss, heatmap_targets, image_batch, peaks

PRIOR = -2.19  # heatmap bias: sigmoid = 0.1, CenterNet's start so the focal loss is not swamped


def block(cin: int, cout: int, stride: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, stride, 1, bias=False), nn.BatchNorm2d(cout), nn.ReLU(inplace=True)
    )


class DetectorPolicy(Policy):
    """Object detector: top-k (class, box, score, region feature) per overview image."""

    name = "detector"
    config_class = DetectorConfig

    def __init__(self, config: DetectorConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        if IMAGE not in config.feature_shapes:
            raise ValueError(
                f"detector config lacks feature_shapes for {IMAGE}; train it on a tabletop or describe "
                "dataset"
            )
        c1, c2, c3 = config.channels
        self.stem = nn.Sequential(block(3, c1, 2), block(c1, c1, 1))
        self.stage4 = nn.Sequential(block(c1, c2, 2), block(c2, c2, 1))
        self.stage8 = nn.Sequential(block(c2, c3, 2), block(c3, c3, 1))
        d = config.feature_dim
        self.fuse = nn.Sequential(
            nn.Conv2d(c2 + c3, d, 1, bias=False), nn.BatchNorm2d(d), nn.ReLU(inplace=True)
        )

        def head(out: int) -> nn.Sequential:
            hidden = config.head_dim
            return nn.Sequential(
                nn.Conv2d(d, hidden, 3, 1, 1), nn.ReLU(inplace=True), nn.Conv2d(hidden, out, 1)
            )

        self.heat, self.size, self.offset = head(config.num_classes), head(2), head(2)
        nn.init.constant_(self.heat[-1].bias, PRIOR)

    @property
    def image_hw(self) -> tuple[int, int]:
        shape = self.config.feature_shapes[IMAGE]  # channel-first (3, H, W)
        return int(shape[1]), int(shape[2])

    def features(self, images: torch.Tensor) -> torch.Tensor:
        """The stride-4 feature map (B, feature_dim, H/4, W/4)."""
        x4 = self.stage4(self.stem(images - 0.5))
        x8 = F.interpolate(self.stage8(x4), size=x4.shape[-2:], mode="nearest")
        return self.fuse(torch.cat([x4, x8], 1))

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        images, labels = image_batch(batch[IMAGE], self.image_hw), batch[LABELS].float()
        if self.training:
            c = self.config
            images, labels = augment(images, labels, c.flip, c.jitter, c.colour_jitter)
        fmap = self.features(images)
        heat_logits = self.heat(fmap)
        h, w = heat_logits.shape[-2:]
        heat, cells, size, offset, mask = heatmap_targets(labels, self.config.num_classes, (h, w))
        heat_loss = focal_loss(heat_logits, heat)
        gather = cells.unsqueeze(1).expand(-1, 2, -1)
        pred_size = self.size(fmap).flatten(2).gather(2, gather).transpose(1, 2)
        pred_offset = self.offset(fmap).flatten(2).gather(2, gather).transpose(1, 2)
        objects = mask.sum().clamp_min(1)
        size_loss = (F.l1_loss(pred_size, size, reduction="none").sum(-1) * mask).sum() / objects
        offset_loss = (F.l1_loss(pred_offset, offset, reduction="none").sum(-1) * mask).sum() / objects
        loss = heat_loss + self.config.size_weight * size_loss + self.config.offset_weight * offset_loss
        return {
            "loss": loss,
            "heatmap": heat_loss.detach(),
            "size": size_loss.detach(),
            "offset": offset_loss.detach(),
        }

    @torch.no_grad()
    def detect(self, images, top_k: int | None = None) -> dict[str, torch.Tensor]:
        """Top-k detections per image: `classes` (1..23), `scores`, `boxes` (ymin, xmin, ymax, xmax,
        normalized) and `features` (the region feature at each detection's cell), each (B, k, ...)."""
        self.eval()
        fmap = self.features(image_batch(images, self.image_hw))
        h, w = fmap.shape[-2:]
        scores, classes, cells = peaks(self.heat(fmap), top_k or self.config.top_k)
        gather = cells.unsqueeze(1)
        size = self.size(fmap).flatten(2).gather(2, gather.expand(-1, 2, -1)).transpose(1, 2)
        offset = self.offset(fmap).flatten(2).gather(2, gather.expand(-1, 2, -1)).transpose(1, 2)
        cy = ((cells // w).float() + offset[..., 0]) / h
        cx = ((cells % w).float() + offset[..., 1]) / w
        boxes = torch.stack(
            [cy - size[..., 0] / 2, cx - size[..., 1] / 2, cy + size[..., 0] / 2, cx + size[..., 1] / 2], -1
        )
        features = fmap.flatten(2).gather(2, gather.expand(-1, fmap.shape[1], -1)).transpose(1, 2)
        return {"classes": classes + 1, "scores": scores, "boxes": boxes.clamp(0, 1), "features": features}

    @torch.no_grad()
    def predict(self, observation: dict[str, Any], samples: int = 1, top_k: int | None = None) -> Prediction:
        """One image's detections; `mean` is the research's k x 5 input: (class, box) per detection,
        the class zeroed below `score_threshold`."""
        found = {k: v[0] for k, v in self.detect(observation[IMAGE], top_k).items()}
        classes = torch.where(found["scores"] >= self.config.score_threshold, found["classes"], 0)
        return Prediction(mean=torch.cat([classes[:, None].float(), found["boxes"]], 1), extras=found)

    # --- data and offline evaluation --------------------------------------------------------------
    def select_samples(self, dataset, split: str):
        """Every `frame_stride`-th frame of each episode (neighbouring frames look alike)."""
        frame = dataset.current_values("frame_index").reshape(-1)
        return dataset.subset(torch.nonzero(frame % self.config.frame_stride == 0).reshape(-1))

    def evaluate_offline(self, dataset) -> dict[str, float]:
        from .evaluation_detector import detection_metrics

        return detection_metrics(self, dataset)["summary"]

    def report_offline(self, dataset, report, out: Path) -> None:
        from .evaluation_detector import report_detections

        report_detections(self, dataset, report, out)


def load_detector(path: str, suite: str, top_k: int | None = None) -> DetectorPolicy:
    """The trained detector in `path`, refused with the reason when it is not a detector, was
    trained for another suite, or (with `top_k`) returns another number of detections."""
    from mmhub.errors import CheckpointError
    from mmhub.policy import load_policy
    from mmhub.runs import read_run_info

    if not path:
        raise CheckpointError(
            "no detector_run given: --set detector_run=RUN, a run of `mmhub train detector`"
        )
    detector = load_policy(path)
    if detector.name != "detector":
        raise CheckpointError(f"detector_run {path} holds a {detector.name} policy, not a detector")
    trained_on = read_run_info(path).get("suite")
    if trained_on is not None and trained_on != suite:
        raise CheckpointError(f"detector_run {path} was trained on suite {trained_on!r}, not {suite!r}")
    if top_k is not None and detector.config.top_k != top_k:
        raise CheckpointError(
            f"detector_run {path} returns {detector.config.top_k} detections; this policy reads {top_k}"
        )
    return detector
