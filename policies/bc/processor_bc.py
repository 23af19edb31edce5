"""Normalization in and out of the BC network."""

from __future__ import annotations

import torch

from mmhub.normalize import Normalizer

from .configuration_bc import BCConfig


class BCProcessor(Normalizer):
    def __init__(self, config: BCConfig, stats: dict | None = None) -> None:
        keys = config.input_features + config.output_features
        super().__init__({k: config.feature_shapes[k] for k in keys}, stats)
        self.config = config

    def inputs(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        """Normalized input features, flattened and concatenated: (B, D_in)."""
        parts = [self.normalize(k, batch[k].float()).flatten(1) for k in self.config.input_features]
        return torch.cat(parts, dim=-1)

    def targets(self, batch: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.normalize(k, batch[k].float()).flatten(1) for k in self.config.output_features]
        return torch.cat(parts, dim=-1)

    def split_outputs(self, flat: torch.Tensor, unnormalize: bool = True) -> dict[str, torch.Tensor]:
        out, start = {}, 0
        for key in self.config.output_features:
            shape = self.config.feature_shapes[key]
            size = int(torch.tensor(shape).prod())
            value = flat[..., start : start + size].reshape(*flat.shape[:-1], *shape)
            out[key] = self.unnormalize(key, value) if unnormalize else value
            start += size
        return out
