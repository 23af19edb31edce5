"""Fingertip tactile arrays from MuJoCo contact forces: 4x7 static taxels per pad and a dynamic channel.

robosuite has no tactile sensing. Each contact touching a pad geom contributes its normal force,
spread over the taxels around the contact point with a Gaussian of one taxel pitch, so the taxels
of a pad sum to the pad's total normal force (newtons). The dynamic channel is the high-passed rate
of change of that total, like the vibration-sensitive channel of a real fingertip sensor.
"""

from __future__ import annotations

import mujoco
import numpy as np

from .features import TAXEL_COLS as COLS
from .features import TAXEL_ROWS as ROWS
from .features import TAXELS


class PadArray:
    """The static taxels of one finger pad (a box geom whose thinnest axis is the contact normal)."""

    def __init__(self, model: mujoco.MjModel, geom_id: int) -> None:
        self.geom_id = geom_id
        half = model.geom_size[geom_id]
        self.normal_axis = int(np.argmin(half))
        across, along = (a for a in range(3) if a != self.normal_axis)
        if half[across] > half[along]:
            across, along = along, across
        # taxel centres on a regular grid over the pad face, in the pad's frame
        u = (np.arange(COLS) + 0.5) / COLS * 2 - 1
        v = (np.arange(ROWS) + 0.5) / ROWS * 2 - 1
        grid_v, grid_u = np.meshgrid(v * half[along], u * half[across], indexing="ij")
        self.centres = np.zeros((TAXELS, 3))
        self.centres[:, across] = grid_u.reshape(-1)
        self.centres[:, along] = grid_v.reshape(-1)
        self.plane_axes = (across, along)
        self.sigma = min(2 * half[across] / COLS, 2 * half[along] / ROWS)
        self._force = np.zeros(6)

    def read(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        taxels = np.zeros(TAXELS)
        pos = data.geom_xpos[self.geom_id]
        mat = data.geom_xmat[self.geom_id].reshape(3, 3)
        for i in range(data.ncon):
            contact = data.contact[i]
            if self.geom_id not in (contact.geom1, contact.geom2):
                continue
            mujoco.mj_contactForce(model, data, i, self._force)
            normal = abs(self._force[0])  # contact frame: normal first
            if normal <= 0:
                continue
            local = mat.T @ (contact.pos - pos)
            offsets = self.centres[:, self.plane_axes] - local[list(self.plane_axes)]
            weights = np.exp(-0.5 * (offsets**2).sum(axis=1) / self.sigma**2)
            taxels += normal * weights / weights.sum()
        return taxels


class GripperTactile:
    """Both pads of one gripper: 2 x 28 static taxels, then one dynamic channel per pad (58 values)."""

    size = 2 * TAXELS + 2

    def __init__(self, model: mujoco.MjModel, pad_geom_ids: tuple[int, int], dt: float, tau: float = 0.05):
        self.pads = [PadArray(model, g) for g in pad_geom_ids]
        self.alpha = tau / (tau + dt)  # first-order high-pass filter coefficient
        self.reset()

    def reset(self) -> None:
        self._last_total = np.zeros(2)
        self._dynamic = np.zeros(2)

    def read(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        static = [pad.read(model, data) for pad in self.pads]
        total = np.array([s.sum() for s in static])
        self._dynamic = self.alpha * (self._dynamic + total - self._last_total)
        self._last_total = total
        return np.concatenate([*static, self._dynamic])
