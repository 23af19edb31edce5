"""The ensemble Kalman filter of Bayesian interaction primitives, over s = [phi, phi_dot, w].

Members start as the training demonstrations (weights, phase 0, phase velocity 1/T of their own
demonstration). Predict: constant phase velocity plus process noise on the phase block. Update with
a partial observation y (the dimensions observed at run time): every member is projected at its
own phase, and the gain comes from the ensemble's deviations alone,

    S = HA HA^T / (E - 1) + R,    K = A HA^T / (E - 1) S^-1,    x_j += K (y + e_j - h(x_j)),

with perturbed observations e_j ~ N(0, R). Phase, phase velocity and weights are all corrected.
"""

from __future__ import annotations

import numpy as np
from mmhub.policies.primitives.representation import Representation


class EnsembleFilter:
    def __init__(
        self,
        representation: Representation,
        weights: np.ndarray,
        phase_velocity: np.ndarray,
        noise: np.ndarray,
        observed: list[str],
        process_noise: tuple[float, float],
        seed: int = 0,
    ) -> None:
        self.rep = representation
        self.initial = np.column_stack([np.zeros(len(weights)), phase_velocity, weights])
        self.observed = list(observed)
        self.noise = noise[self.rep.dims_of(self.observed)]  # R, diagonal, scaled units
        self.process_std = np.sqrt(np.asarray(process_noise, dtype=np.float64))
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        self.members = self.initial.copy()
        self.rng = np.random.default_rng(self.seed)

    @property
    def phase(self) -> np.ndarray:
        return self.members[:, 0]

    @property
    def phase_velocity(self) -> np.ndarray:
        return self.members[:, 1]

    @property
    def weights(self) -> np.ndarray:
        return self.members[:, 2:]

    def predict(self) -> None:
        self.members[:, 0] += self.members[:, 1]
        self.members[:, :2] += self.rng.normal(0.0, 1.0, (len(self.members), 2)) * self.process_std

    def update(self, y: np.ndarray, members: np.ndarray | None = None) -> np.ndarray:
        """Condition on the scaled observation `y`; updates (and returns) `members` in place."""
        x = self.members if members is None else members
        e = len(x)
        h = self.rep.values(x[:, 2:], x[:, 0], self.observed)  # (E, D_o)
        ha = h - h.mean(axis=0)
        a = x - x.mean(axis=0)
        s = ha.T @ ha / (e - 1) + np.diag(self.noise)
        perturbed = y + self.rng.normal(0.0, 1.0, h.shape) * np.sqrt(self.noise)
        # x_j += K innov_j with K = A^T HA S^-1 / (E-1): solve S for the E innovations only,
        # then mix the members' deviations, never forming K (state dim x observed dims)
        mixed = np.linalg.solve(s, (perturbed - h).T).T @ ha.T  # (E, E)
        x += mixed @ a / (e - 1)
        x[:, 1] = np.maximum(x[:, 1], -0.05)  # a phase may run backwards, but not absurdly fast
        return x

    def dense_update(self, y: np.ndarray) -> np.ndarray:
        """Reference: the same update through the full state covariance and a regressed H (slow)."""
        x = self.members.copy()
        e = len(x)
        a = x - x.mean(axis=0)
        h = self.rep.values(x[:, 2:], x[:, 0], self.observed)
        ha = h - h.mean(axis=0)
        covariance = a.T @ a / (e - 1) + 1e-9 * np.eye(x.shape[1])  # (S, S)
        jacobian = np.linalg.lstsq(a, ha, rcond=None)[0].T  # H with HA = A H^T
        s = jacobian @ covariance @ jacobian.T + np.diag(self.noise)
        gain = covariance @ jacobian.T @ np.linalg.inv(s)
        perturbed = y + self.rng.normal(0.0, 1.0, h.shape) * np.sqrt(self.noise)
        return x + (perturbed - h) @ gain.T
