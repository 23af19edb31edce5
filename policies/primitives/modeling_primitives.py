"""What BIP and ProMP share: `PrimitivePolicy` holds the fitted representation (scaling, per-demo
weights, observation noise from the basis-fit error), the command read ahead of the phase, and the
gripper release at a phase threshold; its arrays are buffers saved in model.safetensors.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from mmhub.policy import Policy

from .configuration_primitives import PrimitiveConfig
from .representation import Representation, episode_arrays, modalities_from_config

GRIPPER_CLOSED, GRIPPER_OPEN = 1.0, -1.0
TRAJECTORY_POINTS = 50  # phases at which `predict` reports the remaining trajectory


class PrimitivePolicy(Policy):
    """Shared base of the basis-function families (BIP, ProMP); fitted in closed form."""

    config: PrimitiveConfig

    def __init__(self, config: PrimitiveConfig, stats: dict | None = None) -> None:
        super().__init__(config, stats)
        self.modality_list = modalities_from_config(config.modalities)
        names = [m.name for m in self.modality_list]
        unknown = [n for n in [*config.observed, *config.tare, config.controlled] if n not in names]
        if unknown:
            raise ValueError(
                f"{self.name}: observed/tared/controlled modalities {unknown} are not among {names}"
            )
        dims = sum(m.dims for m in self.modality_list)
        weights = sum(m.weights for m in self.modality_list)
        n = config.num_demos
        self.register_buffer("mean", torch.zeros(dims, dtype=torch.float64))
        self.register_buffer("scale", torch.ones(len(self.modality_list), dtype=torch.float64))
        self.register_buffer("noise", torch.ones(dims, dtype=torch.float64))
        self.register_buffer("weights", torch.zeros(n, weights, dtype=torch.float64))
        self.register_buffer("phase_velocity", torch.zeros(n, dtype=torch.float64))
        self._rep: Representation | None = None
        self.steps, self.released = 0, False
        self.tare_bias: dict[str, np.ndarray] | None = None  # this episode's first tared readings

    @property
    def rep(self) -> Representation:
        if self.config.num_demos == 0:
            raise RuntimeError(f"{self.name} has not been fitted; run `mmhub train {self.name}` first")
        if self._rep is None:
            self._rep = Representation(self.modality_list, self.mean.numpy(), self.scale.numpy())
        return self._rep

    def forward(self, batch: dict[str, Any]) -> dict[str, torch.Tensor]:
        raise NotImplementedError(f"{self.name} is fitted in closed form (`fit`), not by gradient steps")

    def fit(self, dataset) -> dict[str, float]:
        keys = sorted({m.feature for m in self.modality_list})
        demos = episode_arrays(dataset, keys)
        if len(demos) < 2:
            raise ValueError(f"{self.name} needs at least 2 demonstrations, got {len(demos)}")
        rep = Representation.fit(self.modality_list, demos)
        encoded = [rep.encode(demo) for demo in demos]
        lengths = np.array([len(demo[keys[0]]) for demo in demos], dtype=np.float64)
        self.config.num_demos = len(demos)
        self.config.mean_length = float(lengths.mean())
        self.mean, self.scale = torch.from_numpy(rep.mean), torch.from_numpy(rep.scale)
        self.weights = torch.from_numpy(np.stack([w for w, _ in encoded]))
        self.noise = torch.from_numpy(np.mean([r for _, r in encoded], axis=0))
        self.phase_velocity = torch.from_numpy(1.0 / (lengths - 1))
        self._rep = None
        self.reset()
        return {
            "demos": float(len(demos)),
            "mean_length": float(lengths.mean()),
            "fit_rmse_scaled": float(np.sqrt(self.noise.numpy().mean())),
        }

    # --- acting ----------------------------------------------------------------------------
    def reset(self) -> None:
        self.steps = 0
        self.released = False
        self.tare_bias = None

    def command(self, weights: np.ndarray, phase: np.ndarray, ahead: np.ndarray) -> np.ndarray:
        """Joint commands read at `ahead` (per member, averaged), then both gripper commands."""
        rep, name = self.rep, self.config.controlled
        values = rep.values(weights, ahead, [name])
        if values.ndim > 1:
            values = values.mean(axis=0)
        joints = rep.unscaled(values, [name])
        self.released = self.released or float(np.mean(phase)) >= self.config.release_phase
        grip = GRIPPER_OPEN if self.released else GRIPPER_CLOSED
        grippers = np.full(self.config.action_size - len(joints), grip)
        return np.concatenate([joints, grippers]).astype(np.float32)

    def observation_noise(self) -> np.ndarray:
        """R's diagonal for every dimension: basis-fit residual times the (per-modality) scale."""
        scale = np.concatenate(
            [
                np.full(m.dims, self.config.modality_noise.get(m.name, self.config.noise_scale))
                for m in self.modality_list
            ]
        )
        return self.noise.numpy() * scale

    def tared(self, observation: dict[str, Any]) -> dict[str, np.ndarray]:
        """The observation's input features as float arrays, each `tare` modality less its first
        reading of the episode (zeroed there, as the recording zeroed it)."""
        sample = {
            k: np.asarray(v, dtype=np.float64).reshape(-1).copy()
            for k, v in observation.items()
            if k in self.config.input_features
        }
        tared = [self.rep.by_name[n] for n in self.config.tare if self.rep.by_name[n].feature in sample]
        if self.tare_bias is None:
            self.tare_bias = {m.name: m.reading(sample).copy() for m in tared}
        for m in tared:
            m.reading(sample)[:] -= self.tare_bias[m.name]
        return sample

    def observed_values(self, observation: dict[str, Any]) -> np.ndarray:
        return self.rep.scaled(self.tared(observation), self.config.observed)

    def trajectories(self, weights: np.ndarray, phases: np.ndarray) -> np.ndarray:
        """All modalities, unscaled, for each weight vector at its own phases: (S, n, D)."""
        names = [m.name for m in self.modality_list]
        values = self.rep.values(weights[:, None, :], phases, names)
        return self.rep.unscaled(values, names)
