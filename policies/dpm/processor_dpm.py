"""Normalization of tactile windows and angle sequences with the dataset's own statistics, or of
each pad's taxels by that pad's total force (`tactile_input: per_pad`)."""

from __future__ import annotations

import torch

from mmhub.normalize import Normalizer

from .configuration_dpm import ANGLE, TACTILE, DPMConfig

PADS, TAXELS = 2, 28  # the layout of observation.tactile: pad a's taxels, pad b's, one dynamic each


def per_pad(window: torch.Tensor) -> torch.Tensor:
    """(..., 58) -> each pad's taxels as multiples of its mean taxel force, its dynamic channel as a
    fraction of its total force: the contact's shape and relative change, not how hard it squeezes."""
    static = window[..., : PADS * TAXELS].unflatten(-1, (PADS, TAXELS))
    total = static.sum(-1, keepdim=True).clamp_min(1e-3)  # N; an open pad reads zeros
    dynamic = window[..., PADS * TAXELS :].unsqueeze(-1)
    return torch.cat([(TAXELS * static / total).flatten(-2), (dynamic / total).flatten(-2)], dim=-1)


class DPMProcessor(Normalizer):
    def __init__(self, config: DPMConfig, stats: dict | None = None) -> None:
        shapes = {TACTILE: config.feature_shapes[TACTILE], ANGLE: config.feature_shapes[ANGLE]}
        super().__init__(shapes, stats)
        self.tactile_input = config.tactile_input

    def tactile(self, window: torch.Tensor) -> torch.Tensor:
        """(B, T, 58) raw taxels and dynamic channels -> normalized."""
        if self.tactile_input == "per_pad":
            return per_pad(window.float())
        return self.normalize(TACTILE, window.float())

    def angles(self, angles: torch.Tensor) -> torch.Tensor:
        """(B, H) degrees -> normalized."""
        return self.normalize(ANGLE, angles.float().unsqueeze(-1)).squeeze(-1)

    def degrees(self, normalized: torch.Tensor) -> torch.Tensor:
        return self.unnormalize(ANGLE, normalized.unsqueeze(-1)).squeeze(-1)
