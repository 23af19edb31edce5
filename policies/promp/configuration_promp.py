"""ProMP baseline: BIP's representation, a time-indexed phase and Gaussian conditioning."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from mmhub.policies.primitives.configuration_primitives import PrimitiveConfig


@dataclass
class ProMPConfig(PrimitiveConfig):
    type: ClassVar[str] = "promp"
    prior_ridge: float = 1e-4  # added to the weight covariance: 10-17 demos cannot fill 367 dims
