"""Behaviour cloning: an MLP with dropout from observation features to the action.

Monte Carlo dropout (dropout kept on at inference, several passes) gives `predict` its spread.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from mmhub.policy import Policy, Prediction

from .configuration_bc import BCConfig
from .processor_bc import BCProcessor


def _flat_size(config: BCConfig, keys: list[str]) -> int:
    return sum(int(np.prod(config.feature_shapes[k])) for k in keys)


class BCPolicy(Policy):
    """Behaviour-cloning baseline: MLP with dropout, Monte Carlo dropout for uncertainty."""

    name = "bc"
    config_class = BCConfig

    def __init__(self, config: BCConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        missing = [
            k for k in config.input_features + config.output_features if k not in config.feature_shapes
        ]
        if missing:
            raise ValueError(f"bc config lacks feature_shapes for {missing}; train it on a dataset first")
        self.processor = BCProcessor(config, stats)
        layers: list[nn.Module] = []
        width = _flat_size(config, config.input_features)
        for hidden in config.hidden_dims:
            layers += [nn.Linear(width, hidden), nn.ReLU(), nn.Dropout(config.dropout)]
            width = hidden
        layers.append(nn.Linear(width, _flat_size(config, config.output_features)))
        self.network = nn.Sequential(*layers)

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        prediction = self.network(self.processor.inputs(batch))
        loss = F.mse_loss(prediction, self.processor.targets(batch))
        return {"loss": loss, "mse_normalized": loss.detach()}

    @torch.no_grad()
    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        self.eval()
        flat = self.network(self.processor.inputs(self.observation_batch(observation)))
        action = self.processor.split_outputs(flat)[self.config.output_features[0]]
        return action[0].numpy()

    @torch.no_grad()
    def predict(self, observation: dict[str, Any], samples: int = 1) -> Prediction:
        """Mean and spread over `samples` Monte Carlo dropout passes (one batched pass)."""
        inputs = self.processor.inputs(self.observation_batch(observation))
        self.network.train(samples > 1)  # dropout on only when sampling
        draws = self.network(inputs.expand(max(samples, 1), -1))
        self.network.eval()
        key = self.config.output_features[0]
        draws = self.processor.split_outputs(draws)[key]
        return Prediction(
            mean=draws.mean(0), std=draws.std(0) if samples > 1 else torch.zeros_like(draws[0]), samples=draws
        )
