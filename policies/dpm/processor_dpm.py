"""Normalization of tactile windows and angle sequences with the dataset's own statistics."""

from __future__ import annotations

import torch

from mmhub.normalize import Normalizer

from .configuration_dpm import ANGLE, TACTILE, DPMConfig


class DPMProcessor(Normalizer):
    def __init__(self, config: DPMConfig, stats: dict | None = None) -> None:
        shapes = {TACTILE: config.feature_shapes[TACTILE], ANGLE: config.feature_shapes[ANGLE]}
        super().__init__(shapes, stats)

    def tactile(self, window: torch.Tensor) -> torch.Tensor:
        """(B, T, 58) raw taxels and dynamic channels -> normalized."""
        return self.normalize(TACTILE, window.float())

    def angles(self, angles: torch.Tensor) -> torch.Tensor:
        """(B, H) degrees -> normalized."""
        return self.normalize(ANGLE, angles.float().unsqueeze(-1)).squeeze(-1)

    def degrees(self, normalized: torch.Tensor) -> torch.Tensor:
        return self.unnormalize(ANGLE, normalized.unsqueeze(-1)).squeeze(-1)
