"""Rotations, one home: unit quaternions (wxyz, MuJoCo's and viser's order) <-> rotation matrices.

MuJoCo's ``mju_quat2Mat`` / ``mju_mat2Quat`` are pure math (no model, no simulation) and 5-15x
faster than the same formulas in numpy. (Pinocchio's quaternion coefficients are xyzw: convert
at that boundary, not here.)
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np


def quat_to_matrix(q_wxyz: Any) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (4,) wxyz; the quaternion is normalised first."""
    q = np.asarray(q_wxyz, dtype=float).reshape(4)
    R = np.empty(9)
    mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))  # MuJoCo assumes a unit quaternion
    return R.reshape(3, 3)


def matrix_to_quat(R: Any) -> np.ndarray:
    """Unit quaternion (4,) wxyz with w >= 0 of a (3, 3) rotation matrix (det +1)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(R, dtype=float).reshape(9))
    return q if q[0] >= 0.0 else -q  # one of the two equal quaternions, so results compare
