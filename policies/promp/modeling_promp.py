"""Probabilistic movement primitives (Paraschos et al., 2013) as the BIP baseline.

The same basis representation, but the phase is time: phi = t / (mean demo length - 1). The
weights' Gaussian over the demonstrations is conditioned on each step's observed dimensions with
the Kalman equations; commands are read from the posterior mean ahead of the clock.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from mmhub.policies.primitives.modeling_primitives import PrimitivePolicy

from mmhub.policy import Prediction

from .configuration_promp import ProMPConfig


class ProMPPolicy(PrimitivePolicy):
    name = "promp"
    config_class = ProMPConfig
    config: ProMPConfig

    def reset(self) -> None:
        super().reset()
        if self.config.num_demos:
            weights = self.weights.numpy()
            self.mu = weights.mean(axis=0)
            self.sigma = np.cov(weights, rowvar=False) + self.config.prior_ridge * np.eye(weights.shape[1])
            self.observed_noise = self.observation_noise()[self.rep.dims_of(self.config.observed)]
            self.phase_step = 1.0 / max(self.config.mean_length - 1, 1.0)

    @property
    def phase(self) -> float:
        return min(self.steps * self.phase_step, 1.0)

    def conditioned(self, observation: dict[str, Any]) -> tuple[np.ndarray, np.ndarray]:
        """The weights' mean and covariance given this step's observation (Kalman update)."""
        h = self.rep.design(self.phase, self.config.observed)  # (D_o, W)
        y = self.observed_values(observation)
        sh = self.sigma @ h.T
        gain = np.linalg.solve(h @ sh + np.diag(self.observed_noise), sh.T).T  # (W, D_o)
        return self.mu + gain @ (y - h @ self.mu), self.sigma - gain @ sh.T

    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        self.mu, self.sigma = self.conditioned(observation)
        phase = self.phase
        ahead = phase + self.config.lookahead_steps * self.phase_step
        action = self.command(self.mu, np.array(phase), np.array(ahead))
        self.steps += 1
        return action

    def predict(self, observation: dict[str, Any] | None = None, samples: int = 1) -> Prediction:
        """The remaining trajectory from the belief, conditioned on `observation` too (without
        advancing the clock), as BIP's `predict` does."""
        import torch

        mu, sigma = (self.mu, self.sigma) if observation is None else self.conditioned(observation)
        grid = np.linspace(self.phase, 1.0, 50)
        rng = np.random.default_rng(self.config.seed)
        drawn = rng.multivariate_normal(mu, sigma, size=max(samples, 1), method="cholesky")
        paths = self.trajectories(drawn, grid)
        return Prediction(
            mean=torch.from_numpy(self.trajectories(mu[None], grid)[0]),
            std=torch.from_numpy(paths.std(axis=0)),
            samples=torch.from_numpy(paths),
            extras={"phase": self.phase, "phase_grid": grid},
        )
