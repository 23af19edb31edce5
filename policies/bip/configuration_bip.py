"""Bayesian interaction primitives: every hyper-parameter with its default and a one-line reason."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import ClassVar

from mmhub.policies.primitives.configuration_primitives import PrimitiveConfig

from .admittance import SENSOR_IN_TCP


@dataclass
class BIPConfig(PrimitiveConfig):
    type: ClassVar[str] = "bip"
    phase_noise: float = 1e-6  # process noise variance of the phase per step
    # ... and of the phase velocity (phase units per step; demos run at ~4e-3): enough spread for
    # the phase to stop while the bracket is held and to run back when it is pulled back
    # (replayed held-out demos, 40-step hold: the phase advances 0.043 with 1e-6, 0.116 with 1e-8)
    phase_velocity_noise: float = 1e-6
    # phase admittance (admittance.py): phase velocity change per newton of resistance along the
    # object's predicted path, per step; acts while the wrench is observed; 0 turns it off (needs the
    # wrench, tcp and object modalities) ...
    admittance_gain: float = 5e-4
    # ... and the most phase velocity it may reach, in multiples of the fastest demonstration's
    # (its anti-windup; 0: no cap). Both chosen by the table script's --tune 8 on the tuning seeds:
    # successes of 40 (8 undisturbed + 8 per disturbance) 13 at gain 0; 36, 38, 36 at 2.5e-4 with
    # cap none, 2, 3; 36, 40, 37 at 5e-4; 36, 37, 36 at 1e-3
    admittance_max_speedup: float = 2.0
    admittance_dead_band: float = 1.0  # newtons of resistance that do not move the phase
    admittance_horizon: float = 0.02  # phase ahead at which the object's direction of travel is read
    sensor_in_tcp: list[list[float]] = field(default_factory=lambda: [list(r) for r in SENSOR_IN_TCP])
