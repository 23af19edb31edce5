"""Damped least-squares inverse kinematics for one arm's tool site, on a scratch copy of the state."""

from __future__ import annotations

import mujoco
import numpy as np


def rotation_error(target: np.ndarray, current: np.ndarray) -> np.ndarray:
    """Axis-angle vector rotating `current` onto `target` (both 3x3, world frame)."""
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, (target @ current.T).reshape(-1))
    error = np.empty(3)
    mujoco.mju_quat2Vel(error, quat, 1.0)
    return error


class ArmIK:
    """Joint positions that put a site at a pose; other joints of the model are left alone."""

    def __init__(self, model: mujoco.MjModel, site_id: int, qpos_index, dof_index, damping: float = 1e-4):
        self.model = model
        self.data = mujoco.MjData(model)  # scratch: solving never touches the simulation's state
        self.site_id = site_id
        self.qpos_index = np.asarray(qpos_index)
        self.dof_index = np.asarray(dof_index)
        self.damping = damping
        self._jac_pos = np.zeros((3, model.nv))
        self._jac_rot = np.zeros((3, model.nv))

    def site_pose(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        self.data.qpos[self.qpos_index] = q
        mujoco.mj_kinematics(self.model, self.data)
        return self.data.site_xpos[self.site_id].copy(), self.data.site_xmat[self.site_id].reshape(
            3, 3
        ).copy()

    def solve(
        self,
        q_seed: np.ndarray,
        target_pos: np.ndarray,
        target_mat: np.ndarray,
        iterations: int = 3,
        tolerance: float = 1e-5,
    ) -> np.ndarray:
        """A few DLS steps from `q_seed`; per control step the target moves millimetres, so 1-3 suffice."""
        q = np.array(q_seed, dtype=np.float64)
        for _ in range(iterations):
            pos, mat = self.site_pose(q)
            error = np.concatenate([target_pos - pos, rotation_error(target_mat, mat)])
            if np.abs(error).max() < tolerance:
                break
            mujoco.mj_comPos(self.model, self.data)
            mujoco.mj_jacSite(self.model, self.data, self._jac_pos, self._jac_rot, self.site_id)
            jac = np.vstack([self._jac_pos[:, self.dof_index], self._jac_rot[:, self.dof_index]])
            q += jac.T @ np.linalg.solve(jac @ jac.T + self.damping * np.eye(6), error)
        return q

    def solve_global(
        self,
        target_pos: np.ndarray,
        target_mat: np.ndarray,
        prefer,
        seeds: int = 24,
        tolerance: float = 1e-5,
    ) -> np.ndarray | None:
        """A reset-time solve from many seeds (fixed, so deterministic): the converged solution with
        the lowest `prefer(q)` score, angles wrapped to [-pi, pi]; None if no seed converges."""
        rng = np.random.default_rng(0)
        best, best_score = None, np.inf
        for seed in rng.uniform(-np.pi, np.pi, size=(seeds, len(self.qpos_index))):
            q = self.solve(seed, target_pos, target_mat, iterations=300, tolerance=tolerance * 0.1)
            q = (q + np.pi) % (2 * np.pi) - np.pi
            pos, mat = self.site_pose(q)
            if (
                np.linalg.norm(pos - target_pos) > tolerance * 10
                or np.linalg.norm(rotation_error(target_mat, mat)) > 1e-3
            ):
                continue
            score = prefer(q)
            if score < best_score:
                best, best_score = q, score
        return best

    def body_height(self, q: np.ndarray, body_id: int) -> float:
        """World height of a body of the arm at joint positions `q` (forward kinematics only)."""
        self.data.qpos[self.qpos_index] = q
        mujoco.mj_kinematics(self.model, self.data)
        return float(self.data.xpos[body_id][2])
