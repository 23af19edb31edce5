"""Demonstrations as basis weights: the representation BIP and ProMP share.

A demonstration's modalities (joints, TCP, object pose, wrench, the commands sent) are scaled per
modality group (centred per dimension, one scale per group, fitted on all demonstrations), then
each dimension is projected by least squares on its group's basis functions of the phase
phi = t / (T - 1). A demonstration becomes one weight vector w; a weight vector gives every
dimension at any phase.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .basis import Basis

RIDGE = 1e-6  # keeps the least-squares fit well posed for short demonstrations
NOISE_FLOOR = 1e-4  # smallest observation noise variance (scaled units) a dimension gets


@dataclass(frozen=True)
class Modality:
    name: str
    feature: str
    start: int
    stop: int
    basis: Basis

    @property
    def dims(self) -> int:
        return self.stop - self.start

    @property
    def weights(self) -> int:
        return self.dims * self.basis.count

    def reading(self, sample: dict[str, np.ndarray]) -> np.ndarray:
        """This modality's raw values in a frame (or a (T, ...) trajectory) of features (a view)."""
        return np.asarray(sample[self.feature], dtype=np.float64)[..., self.start : self.stop]


def modalities_from_config(spec: dict[str, dict]) -> list[Modality]:
    """`{name: {feature, dims: [start, stop], basis, size, width}}` as Modality objects.

    Sorted by name: config.json is written with sorted keys, and the weight layout must not
    depend on the order a dict happened to have."""
    out = []
    for name, entry in sorted(spec.items()):
        try:
            start, stop = entry["dims"]
            basis = Basis(entry["basis"], int(entry["size"]), float(entry.get("width", 0.0)))
            out.append(Modality(name, entry["feature"], int(start), int(stop), basis))
        except (KeyError, TypeError, ValueError) as error:
            raise ValueError(f"modality {name!r} is malformed ({error}): {entry}") from error
    return out


class Representation:
    """Scaling and basis projection of every modality; weight layout is modality, dim, basis."""

    def __init__(self, modalities: list[Modality], mean: np.ndarray, scale: np.ndarray) -> None:
        self.modalities = modalities
        self.by_name = {m.name: m for m in modalities}
        self.mean = np.asarray(mean, dtype=np.float64)  # per dimension, all modalities concatenated
        self.scale = np.asarray(scale, dtype=np.float64)  # per modality
        self.dim_offset, self.weight_offset = {}, {}
        d = w = 0
        for m in modalities:
            self.dim_offset[m.name], self.weight_offset[m.name] = d, w
            d, w = d + m.dims, w + m.weights
        self.num_dims, self.num_weights = d, w

    @classmethod
    def fit(cls, modalities: list[Modality], demos: list[dict[str, np.ndarray]]) -> Representation:
        means, scales = [], []
        for m in modalities:
            values = np.concatenate([demo[m.feature][:, m.start : m.stop] for demo in demos])
            mean = values.mean(axis=0)
            means.append(mean)
            scales.append(max(float(np.std(values - mean)), 1e-6))
        return cls(modalities, np.concatenate(means), np.array(scales))

    # --- scaling ---------------------------------------------------------------------------
    def dims_of(self, names: list[str]) -> np.ndarray:
        return np.concatenate(
            [np.arange(self.dim_offset[n], self.dim_offset[n] + self.by_name[n].dims) for n in names]
        )

    def scaled(self, sample: dict[str, np.ndarray], names: list[str]) -> np.ndarray:
        """The named modalities of one frame (or a (T, ...) trajectory), scaled, concatenated."""
        parts = []
        for n in names:
            m = self.by_name[n]
            i = self.dim_offset[n]
            parts.append(
                (m.reading(sample) - self.mean[i : i + m.dims]) / self.scale[self.modalities.index(m)]
            )
        return np.concatenate(parts, axis=-1)

    def unscaled(self, values: np.ndarray, names: list[str]) -> np.ndarray:
        scale = np.concatenate(
            [np.full(self.by_name[n].dims, self.scale[self.modalities.index(self.by_name[n])]) for n in names]
        )
        return values * scale + self.mean[self.dims_of(names)]

    # --- weights ---------------------------------------------------------------------------
    def encode(self, demo: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        """Least-squares weights of one demonstration and the fit's residual variance per dim."""
        length = len(next(iter(demo.values())))
        phase = np.linspace(0.0, 1.0, length)
        weights, residuals = [], []
        for m in self.modalities:
            design = m.basis(phase)  # (T, B)
            target = self.scaled(demo, [m.name])  # (T, D)
            gram = design.T @ design + RIDGE * np.eye(m.basis.count)
            w = np.linalg.solve(gram, design.T @ target)  # (B, D)
            weights.append(w.T.reshape(-1))  # dim-major
            residuals.append(((target - design @ w) ** 2).mean(axis=0))
        return np.concatenate(weights), np.maximum(np.concatenate(residuals), NOISE_FLOOR)

    def values(self, weights: np.ndarray, phase: np.ndarray, names: list[str]) -> np.ndarray:
        """Scaled values of the named modalities: weights (..., W), phase (...) -> (..., D)."""
        phase = np.clip(phase, 0.0, 1.0)  # polynomials and sigmoids are only fitted on [0, 1]
        parts = []
        for n in names:
            m = self.by_name[n]
            o = self.weight_offset[n]
            w = weights[..., o : o + m.weights].reshape(*weights.shape[:-1], m.dims, m.basis.count)
            parts.append(np.einsum("...b,...db->...d", m.basis(phase), w))
        return np.concatenate(parts, axis=-1)

    def design(self, phase: float, names: list[str]) -> np.ndarray:
        """The linear map from all weights to the named modalities' scaled values at one phase."""
        rows = np.zeros((len(self.dims_of(names)), self.num_weights))
        r = 0
        for n in names:
            m = self.by_name[n]
            phi = m.basis(np.clip(phase, 0.0, 1.0))
            o = self.weight_offset[n]
            for d in range(m.dims):
                rows[r, o + d * m.basis.count : o + (d + 1) * m.basis.count] = phi
                r += 1
        return rows


def episode_arrays(dataset, keys: list[str]) -> list[dict[str, np.ndarray]]:
    """Every episode of a WindowedDataset as full-length numpy arrays of `keys`."""
    per_key = {k: dataset.episode_values(k) for k in keys}
    return [{k: per_key[k][i].double().numpy() for k in keys} for i in range(len(dataset.episodes))]
