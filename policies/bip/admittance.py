"""Phase admittance: the force that resists where the primitive is about to carry the object slows
BIP's phase, and a force that carries it along speeds the phase up.

Why: with compliant arms a held bracket still gives a little toward every command, and the filter
explains that lag in the members' weights rather than in time, so the phase creeps on at most of its
pace until the arms push through whoever holds it. The wrists feel the grip long before the poses
show it. The resistance is the summed wrist force, in the world frame, along the object's predicted
direction of travel; outside a dead band every member's phase velocity changes by `gain` per newton
per step, as an admittance controller turns force into velocity:

    d = p(w_mean, phi + horizon) - p(w_mean, phi),     r = (R_l S f_l + R_r S f_r) . d / |d|,
    phi_dot_j -= gain * sign(r) * max(|r| - dead_band, 0),    phi_dot_j <= max_speedup * max_k phi_dot_k^demo

The cap is the integral's anti-windup: pulled along by a hurried partner, the velocity would build up
until the phase had overtaken the partner, and when the partner stops the primitive would push
through them (the exploration probe behind it is in the README's insertion notes).

with p the object's position modality, R the observed tool orientation, S the sensor frame in the
tool frame and f the (tared) wrist forces.
"""

from __future__ import annotations

import numpy as np
from mmhub.policies.primitives.representation import Representation

# The F/T sensor frame in the tool-centre-point frame (both UR5e arms of the insertion scene, a
# quarter turn about the tool axis; tests check it against the simulator's sites)
SENSOR_IN_TCP = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
POSE_DIMS = 7  # xyz + quaternion wxyz per tool (observation.tcp) and for the object
WRENCH_DIMS = 6  # fx fy fz tx ty tz per arm (observation.wrench)


def quaternion_matrix(wxyz: np.ndarray) -> np.ndarray:
    """The rotation matrix of a unit quaternion (w, x, y, z)."""
    w, x, y, z = np.asarray(wxyz, dtype=np.float64) / np.linalg.norm(wxyz)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def wrist_force_world(wrench: np.ndarray, tcp: np.ndarray, sensor_in_tcp: np.ndarray) -> np.ndarray:
    """The arms' F/T forces rotated into the world frame and summed: (3,)."""
    total = np.zeros(3)
    for arm in range(len(wrench) // WRENCH_DIMS):
        force = wrench[arm * WRENCH_DIMS : arm * WRENCH_DIMS + 3]
        tool = quaternion_matrix(tcp[arm * POSE_DIMS + 3 : (arm + 1) * POSE_DIMS])
        total += tool @ sensor_in_tcp @ force
    return total


class PhaseAdmittance:
    """Turns the resistance along the object's predicted path into a change of phase velocity."""

    def __init__(
        self,
        representation: Representation,
        gain: float,
        max_speed: float,
        dead_band: float,
        horizon: float,
        sensor_in_tcp: np.ndarray,
    ) -> None:
        self.rep = representation
        self.gain, self.max_speed = gain, max_speed
        self.dead_band, self.horizon = dead_band, horizon
        self.sensor_in_tcp = np.asarray(sensor_in_tcp, dtype=np.float64)

    def direction(self, weights: np.ndarray, phase: float) -> np.ndarray | None:
        """Unit direction the object is predicted to move from `phase`; None where it rests."""
        phases = np.array([phase, min(phase + self.horizon, 1.0)])
        path = self.rep.unscaled(self.rep.values(weights, phases, ["object"]), ["object"])[:, :3]
        step = path[1] - path[0]
        norm = np.linalg.norm(step)
        return step / norm if norm > 1e-6 else None

    def resistance(self, weights: np.ndarray, phase: float, wrench: np.ndarray, tcp: np.ndarray) -> float:
        """Newtons against the predicted motion (negative: the load pulls the object along)."""
        direction = self.direction(weights, phase)
        if direction is None:
            return 0.0
        return float(wrist_force_world(wrench, tcp, self.sensor_in_tcp) @ direction)

    def phase_velocity(self, velocity: np.ndarray, resistance: float) -> np.ndarray:
        """Every member's phase velocity after this step's `resistance` (no cap while max_speed is 0)."""
        excess = max(abs(resistance) - self.dead_band, 0.0)
        changed = velocity - self.gain * float(np.sign(resistance)) * excess
        return np.minimum(changed, self.max_speed) if self.max_speed else changed
