"""Normalization from a dataset's own statistics, stored as buffers so it saves with the model."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from mmhub.errors import DatasetError

EPS = 1e-6


class Normalizer(nn.Module):
    """Mean/std normalization for a fixed set of features."""

    def __init__(self, shapes: dict[str, list[int]], stats: dict[str, dict] | None = None) -> None:
        super().__init__()
        self.keys = sorted(shapes)
        for key in self.keys:
            mean = torch.zeros(shapes[key])
            std = torch.ones(shapes[key])
            if stats is not None:
                mean, std = (_statistic(stats, key, name, mean.shape) for name in ("mean", "std"))
            self.register_buffer(self._name(key, "mean"), mean)
            self.register_buffer(self._name(key, "std"), std.clamp_min(EPS))

    @staticmethod
    def _name(key: str, stat: str) -> str:
        return f"{key.replace('.', '__')}__{stat}"

    def _stats(self, key: str) -> tuple[torch.Tensor, torch.Tensor]:
        return getattr(self, self._name(key, "mean")), getattr(self, self._name(key, "std"))

    def normalize(self, key: str, value: torch.Tensor) -> torch.Tensor:
        mean, std = self._stats(key)
        return (value - mean) / std

    def unnormalize(self, key: str, value: torch.Tensor) -> torch.Tensor:
        mean, std = self._stats(key)
        return value * std + mean


def _statistic(stats: dict, key: str, name: str, shape: torch.Size) -> torch.Tensor:
    """One statistic of a feature, shaped like it; a DatasetError when the dataset lacks it."""
    if name not in stats.get(key, {}):
        raise DatasetError(f"the dataset's statistics (meta/stats.json) have no {name} for {key!r}")
    value = torch.as_tensor(np.asarray(stats[key][name]), dtype=torch.float32)
    if value.numel() != shape.numel():
        raise DatasetError(
            f"the dataset's {name} of {key!r} has {value.numel()} values, the feature has {shape.numel()}"
        )
    return value.reshape(shape)
