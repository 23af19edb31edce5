"""Basis functions of a phase in [0, 1]: y_d(phi) = Phi(phi)^T w_d.

The research's choices per modality: joints Gaussian (5 functions, variance 0.1), TCP Gaussian
(7, 0.2), object pose Sigmoidal (11, scale 0.15), wrench Polynomial (degree 5). Centres are evenly
spaced over the phase range; a Gaussian's width is its variance, not its sigma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Basis:
    kind: str  # gaussian | sigmoidal | polynomial
    size: int  # number of functions (gaussian, sigmoidal) or the degree (polynomial)
    width: float = 0.0  # gaussian variance, sigmoidal scale; unused by polynomials

    def __post_init__(self) -> None:
        if self.kind not in ("gaussian", "sigmoidal", "polynomial"):
            raise ValueError(f"unknown basis kind {self.kind!r}; use gaussian, sigmoidal or polynomial")
        if self.size < 1 or (self.kind != "polynomial" and self.width <= 0):
            raise ValueError(f"{self.kind} basis needs size >= 1 and a positive width, got {self}")

    @property
    def count(self) -> int:
        return self.size + 1 if self.kind == "polynomial" else self.size

    def __call__(self, phase: np.ndarray) -> np.ndarray:
        """Basis values, shape (*phase.shape, count)."""
        phase = np.asarray(phase, dtype=np.float64)[..., None]
        if self.kind == "polynomial":
            return phase ** np.arange(self.size + 1)
        centres = np.linspace(0.0, 1.0, self.size)
        if self.kind == "gaussian":
            return np.exp(-((phase - centres) ** 2) / (2 * self.width))
        return 1.0 / (1.0 + np.exp(-(phase - centres) / self.width))
