"""Bayesian interaction primitives: every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from mmhub.policies.primitives.configuration_primitives import PrimitiveConfig


@dataclass
class BIPConfig(PrimitiveConfig):
    type: ClassVar[str] = "bip"
    phase_noise: float = 1e-6  # process noise variance of the phase per step
    # ... and of the phase velocity (phase units per step; demos run at ~4e-3): enough spread for
    # the phase to stop while the bracket is held and to run back when it is pulled back
    # (replayed held-out demos, 40-step hold: the phase advances 0.043 with 1e-6, 0.116 with 1e-8)
    phase_velocity_noise: float = 1e-6
