"""Rotations, one home: unit quaternions (wxyz, MuJoCo's and viser's order) <-> rotation matrices,
and SLERP (of two quaternions, and of knot orientations along arc length).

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


def angle_axis(R: Any) -> tuple[float, np.ndarray]:
    """(angle [rad] in [0, pi], unit axis (3,)) of a rotation matrix: R = Rot(axis, angle); the
    axis is (1, 0, 0) for no rotation. Through the quaternion: well conditioned up to pi."""
    q = matrix_to_quat(R)  # w >= 0: the angle in [0, pi]
    s = float(np.linalg.norm(q[1:]))
    if s < 1e-15:
        return 0.0, np.array([1.0, 0.0, 0.0])
    return 2.0 * float(np.arctan2(s, q[0])), q[1:] / s


def _unit_quats(q: Any, name: str) -> np.ndarray:
    a = np.array(q, dtype=float) if not isinstance(q, np.ndarray) else q.astype(float)
    if a.shape[-1:] != (4,):
        raise ValueError(f"{name} must have shape (..., 4) (wxyz), got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite")
    n = np.linalg.norm(a, axis=-1, keepdims=True)
    if np.any(n < 1e-9):
        raise ValueError(f"{name} must be non-zero quaternions (wxyz)")
    return np.where(np.abs(n - 1.0) <= 4 * np.finfo(float).eps, a, a / n)  # unit inputs kept bit-exact


def _slerp_rows(q0: np.ndarray, q1: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Row-wise shortest-arc SLERP of unit quaternions q0, q1 (N, 4) at fractions u (N,)."""
    dot = np.sum(q0 * q1, axis=-1)
    q1 = np.where(dot[:, None] < 0.0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin_t = np.sin(theta)
    small = sin_t < 1e-9
    safe = np.where(small, 1.0, sin_t)
    w0 = np.where(small, 1.0 - u, np.sin((1.0 - u) * theta) / safe)
    w1 = np.where(small, u, np.sin(u * theta) / safe)
    q = w0[:, None] * q0 + w1[:, None] * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    q = np.where((u == 0.0)[:, None], q0, q)
    return np.where((u == 1.0)[:, None], q1, q)


def slerp(q0: Any, q1: Any, u: Any) -> np.ndarray:
    """Shortest-arc spherical linear interpolation of wxyz quaternions.

    Inputs are normalised (zero or non-finite quaternions are rejected). u = 0 returns q0 and
    u = 1 returns q1 (or -q1 when that is the shorter arc) exactly.

    Args:
        q0: (4,) or (N, 4) start quaternion(s), wxyz.
        q1: (4,) or (N, 4) end quaternion(s), wxyz.
        u: interpolation fraction(s), scalar or (N,), finite (values outside [0, 1] extrapolate).
            Rows of q0, q1 and u broadcast against each other.

    Returns:
        (4,) if all inputs are single, else (N, 4) unit quaternions, wxyz.
    """
    q0, q1 = _unit_quats(q0, "q0"), _unit_quats(q1, "q1")
    if q0.ndim > 2 or q1.ndim > 2:
        raise ValueError(f"q0 and q1 must have shape (4,) or (N, 4), got {q0.shape} and {q1.shape}")
    ua = np.asarray(u, dtype=float)
    if ua.ndim > 1 or not np.all(np.isfinite(ua)):
        raise ValueError(f"u must be a finite scalar or (N,) array, got shape {ua.shape}")
    try:
        n = np.broadcast_shapes(q0.shape[:-1], q1.shape[:-1], ua.shape)
    except ValueError:
        raise ValueError(
            f"q0 {q0.shape}, q1 {q1.shape} and u {ua.shape} do not broadcast to N rows"
        ) from None
    rows = n[0] if n else 1
    out = _slerp_rows(
        np.broadcast_to(q0, (rows, 4)), np.broadcast_to(q1, (rows, 4)), np.broadcast_to(ua, (rows,))
    )
    return out if n else out[0]


def orientation_along(s_knots: Any, quats_knots: Any, s: Any) -> np.ndarray:
    """Orientation as a function of arc length: SLERP between knots, linear in s.

    Consecutive knots are first put in the same hemisphere. Queries outside the knot range are
    clamped. At a repeated knot (a zero-length interval, e.g. a pure rotation) the query takes
    the orientation of the *earlier* interval's end, so the rotation appears as a jump there.

    Args:
        s_knots: (K,) nondecreasing arc lengths of the knots [m], K >= 1.
        quats_knots: (K, 4) knot orientations, wxyz.
        s: arc length(s) to evaluate [m], scalar or (N,).

    Returns:
        (4,) for scalar s, else (N, 4) unit quaternions, wxyz.
    """
    sk = np.asarray(s_knots, dtype=float)
    if sk.ndim != 1 or sk.size < 1 or not np.all(np.isfinite(sk)) or np.any(np.diff(sk) < 0):
        raise ValueError("s_knots must be a finite, nondecreasing (K,) array with K >= 1")
    qk = _unit_quats(quats_knots, "quats_knots")
    if qk.shape != (sk.size, 4):
        raise ValueError(f"quats_knots must have shape ({sk.size}, 4), got {qk.shape}")
    qk = qk.copy()
    for i in range(1, len(qk)):
        if np.dot(qk[i - 1], qk[i]) < 0.0:
            qk[i] = -qk[i]
    sa = np.asarray(s, dtype=float)
    if sa.ndim > 1 or not np.all(np.isfinite(sa)):
        raise ValueError(f"s must be a finite scalar or (N,) array, got shape {sa.shape}")
    flat = np.atleast_1d(sa)
    if sk.size == 1:
        out = np.broadcast_to(qk[0], (flat.size, 4)).copy()
    else:
        x = np.clip(flat, sk[0], sk[-1])
        i = np.clip(np.searchsorted(sk, x, side="left") - 1, 0, sk.size - 2)
        length = sk[i + 1] - sk[i]
        u = np.where(length > 0.0, (x - sk[i]) / np.where(length > 0.0, length, 1.0), 1.0)
        out = _slerp_rows(qk[i], qk[i + 1], np.clip(u, 0.0, 1.0))
    return out[0] if sa.ndim == 0 else out


def turn_along(R0: Any, R1: Any, u: Any) -> np.ndarray:
    """The tool's orientation at fractions u of a turn from R0 to R1, as rotation matrices:
    :func:`slerp` (shortest arc) of their quaternions, as the compiled step commands it (SLERP
    linear in path position).

    Args:
        R0, R1: (3, 3) rotation matrices at the turn's start and end.
        u: (N,) fractions of the turn (0: R0, 1: R1).

    Returns:
        (N, 3, 3) rotation matrices.
    """
    q = slerp(matrix_to_quat(R0), matrix_to_quat(R1), np.asarray(u, dtype=float).reshape(-1))
    return np.stack([quat_to_matrix(row) for row in q])
