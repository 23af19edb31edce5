"""Bayesian interaction primitives (ensemble BIP) behind the common policy interface.

`BIPPolicy` estimates phase, phase velocity and basis weights jointly with the ensemble Kalman
filter; what it shares with ProMP (representation, commands, release) is
`mmhub.policies.primitives.PrimitivePolicy`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from mmhub.policies.primitives.modeling_primitives import TRAJECTORY_POINTS, PrimitivePolicy
from mmhub.policies.primitives.representation import episode_arrays

from mmhub.policy import Prediction

from .admittance import PhaseAdmittance
from .configuration_bip import BIPConfig
from .filter import EnsembleFilter

ADMITTANCE_MODALITIES = ("object", "tcp", "wrench")  # the path, the tools' orientation, the forces


class BIPPolicy(PrimitivePolicy):
    """Ensemble BIP: phase, phase velocity and basis weights filtered jointly, online."""

    name = "bip"
    config_class = BIPConfig
    config: BIPConfig

    _filter: EnsembleFilter | None = None  # built from the fitted arrays on first use
    resistance = 0.0  # newtons against the predicted motion at the last step (phase admittance)

    def __init__(self, config: BIPConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        names = [m.name for m in self.modality_list]
        missing = [n for n in ADMITTANCE_MODALITIES if n not in names]
        if config.admittance_gain and missing:
            raise ValueError(
                f"{self.name}: admittance_gain needs the modalities {missing}; set it to 0 without them"
            )

    @property
    def filter(self) -> EnsembleFilter:
        if self._filter is None:
            self._filter = EnsembleFilter(
                self.rep,
                self.weights.numpy(),
                self.phase_velocity.numpy(),
                self.observation_noise(),
                self.config.observed,
                (self.config.phase_noise, self.config.phase_velocity_noise),
                seed=self.config.seed,
            )
        return self._filter

    def fit(self, dataset) -> dict[str, float]:
        self._filter = None
        return super().fit(dataset)

    def reset(self, observed: list[str] | None = None) -> None:
        """Start an episode: the ensemble back to the demonstrations, its noise re-seeded. With
        `observed`, condition on those modalities from now on (a new filter, e.g. F/T added)."""
        if observed is not None:
            names = [m.name for m in self.modality_list]
            unknown = [n for n in observed if n not in names]
            if unknown:
                raise ValueError(f"{self.name}: observed modalities {unknown} are not among {names}")
            self.config.observed = list(observed)
            self._filter = None
        super().reset()
        if self.config.num_demos:
            self.filter.reset()

    @property
    def admittance(self) -> PhaseAdmittance | None:
        """The phase admittance, while the F/T sensors it reads are observed (not for a no-F/T BIP)."""
        c = self.config
        if not c.admittance_gain or "wrench" not in c.observed:
            return None
        return PhaseAdmittance(
            self.rep,
            c.admittance_gain,
            c.admittance_max_speedup * float(self.phase_velocity.max()),
            c.admittance_dead_band,
            c.admittance_horizon,
            c.sensor_in_tcp,
        )

    def step_filter(self, observation: dict[str, Any]) -> None:
        """Advance the filter one control step, condition it on `observation`, then let the
        resistance the wrists feel along the predicted path change the phase velocity."""
        f = self.filter
        if self.steps > 0:
            f.predict()
        sample = self.tared(observation)
        f.update(self.rep.scaled(sample, self.config.observed))
        admittance = self.admittance
        if admittance is not None:
            wrench, tcp = (self.rep.by_name[n].reading(sample) for n in ("wrench", "tcp"))
            self.resistance = admittance.resistance(
                f.weights.mean(axis=0), float(f.phase.mean()), wrench, tcp
            )
            f.phase_velocity[:] = admittance.phase_velocity(f.phase_velocity, self.resistance)
        self.steps += 1

    def select_action(self, observation: dict[str, Any]) -> np.ndarray:
        self.step_filter(observation)
        f = self.filter
        ahead = f.phase + self.config.lookahead_steps * f.phase_velocity
        return self.command(f.weights, f.phase, ahead)

    def predict(self, observation: dict[str, Any] | None = None, samples: int = 1) -> Prediction:
        """The belief (conditioned on `observation` too, without advancing the filter): phase,
        its spread, and the remaining trajectory of every modality with its spread.

        `samples` trajectories are drawn from a Gaussian over the ensemble's weights (the
        ensemble itself when `samples` is at most its size)."""
        f = self.filter
        members = f.members.copy()
        if observation is not None:
            f.update(self.observed_values(observation), members)
        phase, weights = members[:, 0], members[:, 2:]
        grid = np.linspace(np.clip(phase.mean(), 0, 1), 1.0, TRAJECTORY_POINTS)
        if samples <= len(members):
            drawn = weights[:samples]
        else:
            mean = weights.mean(axis=0)
            deviations = (weights - mean) / np.sqrt(len(weights) - 1)  # low-rank covariance factor
            drawn = mean + f.rng.standard_normal((samples, len(weights))) @ deviations
        paths = self.trajectories(drawn, grid)
        return Prediction(
            mean=torch.from_numpy(paths.mean(axis=0)),
            std=torch.from_numpy(paths.std(axis=0)),
            samples=torch.from_numpy(paths),
            extras={
                "phase": float(phase.mean()),
                "phase_std": float(phase.std()),
                "phase_velocity": float(members[:, 1].mean()),
                "phase_grid": grid,
                "columns": self.column_names(),
            },
        )

    def column_names(self) -> dict[str, tuple[int, int]]:
        """Where each modality sits in a trajectory's last axis."""
        return {
            m.name: (self.rep.dim_offset[m.name], self.rep.dim_offset[m.name] + m.dims)
            for m in self.modality_list
        }

    def track_phase(self, demo: dict[str, np.ndarray]) -> np.ndarray:
        """Filter a whole recorded demonstration; the estimated phase at each of its frames."""
        self.reset()
        estimates = []
        for t in range(len(next(iter(demo.values())))):
            self.step_filter({k: v[t] for k, v in demo.items()})
            estimates.append(float(self.filter.phase.mean()))
        return np.array(estimates)

    def evaluate_offline(self, dataset) -> dict[str, float]:
        """Phase tracking error on (held-out) demonstrations: mean |phi_hat - phi_true|."""
        demos = episode_arrays(dataset, self.config.input_features)
        errors = [
            np.abs(self.track_phase(d) - np.linspace(0, 1, len(d[self.config.input_features[0]]))).mean()
            for d in demos
        ]
        self.reset()
        return {
            "phase_tracking_error": float(np.mean(errors)),
            "phase_tracking_error_max": float(np.max(errors)),
            "demos": float(len(demos)),
        }
