"""The tabletop oracle's settings: it has no weights and trains on nothing."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.policy import PolicyConfig

# what it reads: the acting arm, both TCPs, object poses per slot, the target slot, the slots' classes
OBSERVED = [
    "observation.state",
    "observation.joints",
    "observation.tcp",
    "observation.environment_state",
    "annotation.target",
    "annotation.objects",
]


@dataclass
class OracleConfig(PolicyConfig):
    type: ClassVar[str] = "oracle"
    input_features: list[str] = field(default_factory=lambda: list(OBSERVED))
    output_features: list[str] = field(default_factory=lambda: ["action"])
