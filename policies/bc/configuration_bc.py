"""Behaviour-cloning baseline: every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.policy import PolicyConfig


@dataclass
class BCConfig(PolicyConfig):
    type: ClassVar[str] = "bc"
    hidden_dims: list[int] = field(default_factory=lambda: [256, 256])  # small MLP: low-dim inputs
    dropout: float = 0.1  # regularises, and is the source of Monte Carlo uncertainty in `predict`
    mc_samples: int = 50  # stochastic passes when `predict` is asked for a spread without a count
    steps: int = 2000
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 1e-5
