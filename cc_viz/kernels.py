"""Compiled (numba) kernels for the 1 kHz control step: arm dynamics, the control law, the RLS update.

Why: at these sizes (7 joints, 6x6 task space) numpy and Pinocchio's Python bindings cost ~1 us per
call in overhead alone, and a control step made ~100 such calls. Here each of ``arm_terms``,
``osc_torque`` and ``rls_step`` is one call of plain loops over preallocated arrays.

``arm_terms`` is a rigid-body algorithm for the Panda's serial chain of revolute joints, with the
model's numbers (joint placements, axes, inertias, end-effector frame) read from the Pinocchio
model (``robot.pinocchio_model()``, the one URDF). Pinocchio stays the reference: tests pin every
term and the resulting torques to ``dynamics.ArmDynamics.update_reference`` and
``TaskSpaceController.compute_reference``. Conventions are Pinocchio's: spatial vectors
[linear; angular] in world axes at the world origin, Jacobians LOCAL_WORLD_ALIGNED at the
end-effector, the Christoffel-consistent Coriolis matrix

    C_jk = S_j^T (Ic_m (v_k x S_k) + Bc_m S_k),   m = max(j, k),

with S_j joint j's world motion axis, v_k body k's velocity, Ic_m / Bc_m the composite (subtree)
inertia and body Coriolis matrix B(v) w = 1/2 (v x* I w - I (v x w) + w x* I v) (Echeandia and
Wensing 2021; Pinocchio's ``computeCoriolisMatrix`` computes the same matrix).

Compiled code is cached on disk (``cache=True``): next to this module, or where numba falls back
to when that is not writable (``NUMBA_CACHE_DIR``, set below to a user cache directory if unset).
The first call after an install compiles (seconds); later processes load the cache.
"""

from __future__ import annotations

import math
import os
import pathlib
import tempfile


def _cache_dir_fallback() -> None:
    """Point numba's cache at a writable directory when the package's own is read-only (an
    installed wheel in a system site-packages). Numba has a user-wide fallback too, but not for
    every layout (e.g. no home directory): this makes it explicit."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    here = pathlib.Path(__file__).resolve().parent
    if os.access(here, os.W_OK):
        return
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    if not os.access(os.path.dirname(base) if not os.path.isdir(base) else base, os.W_OK):
        base = tempfile.gettempdir()
    os.environ["NUMBA_CACHE_DIR"] = os.path.join(base, "cc_viz", "numba")


_cache_dir_fallback()

import numpy as np  # noqa: E402
from numba import njit  # noqa: E402


# ---------------------------------------------------------------------- small spatial helpers
@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _motion_cross(v, s, out):
    """out = v x s for spatial motion vectors [lin; ang]."""
    out[0] = v[4] * s[2] - v[5] * s[1] + v[1] * s[5] - v[2] * s[4]
    out[1] = v[5] * s[0] - v[3] * s[2] + v[2] * s[3] - v[0] * s[5]
    out[2] = v[3] * s[1] - v[4] * s[0] + v[0] * s[4] - v[1] * s[3]
    out[3] = v[4] * s[5] - v[5] * s[4]
    out[4] = v[5] * s[3] - v[3] * s[5]
    out[5] = v[3] * s[4] - v[4] * s[3]


@njit(cache=True)
def _force_cross(v, f, out):
    """out = v x* f for a motion v and a force f, both [lin; ang]."""
    out[0] = v[4] * f[2] - v[5] * f[1]
    out[1] = v[5] * f[0] - v[3] * f[2]
    out[2] = v[3] * f[1] - v[4] * f[0]
    out[3] = v[4] * f[5] - v[5] * f[4] + v[1] * f[2] - v[2] * f[1]
    out[4] = v[5] * f[3] - v[3] * f[5] + v[2] * f[0] - v[0] * f[2]
    out[5] = v[3] * f[4] - v[4] * f[3] + v[0] * f[1] - v[1] * f[0]


@njit(cache=True)
def _spatial_inertia(m, c, Ic, out):
    """6x6 spatial inertia at the world origin of mass m [kg] with centre c (3,) and rotational
    inertia Ic (3, 3) about c, world axes: f = m v - m [c]x w, n = m [c]x v + (Ic - m [c]x [c]x) w."""
    cx = np.array(((0.0, -c[2], c[1]), (c[2], 0.0, -c[0]), (-c[1], c[0], 0.0)))
    for i in range(3):
        for j in range(3):
            out[i, j] = m if i == j else 0.0
            out[i, 3 + j] = -m * cx[i, j]
            out[3 + i, j] = m * cx[i, j]
            s = 0.0
            for k in range(3):
                s += cx[i, k] * cx[k, j]
            out[3 + i, 3 + j] = Ic[i, j] - m * s


@njit(cache=True)
def _cholesky_upper(A, U):
    """A = U^T U from A's upper triangle (as LAPACK dpotrf 'U'); False if A is not positive definite."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i):
            U[i, j] = 0.0
        for j in range(i, n):
            s = A[i, j]
            for k in range(i):
                s -= U[k, i] * U[k, j]
            if i == j:
                if not s > 0.0:  # also catches NaN
                    return False
                U[i, i] = math.sqrt(s)
            else:
                U[i, j] = s / U[i, i]
    return True


@njit(cache=True)
def _inverse_from_upper(U, Ainv):
    """A^-1 = U^-1 U^-T (exactly symmetric) for A = U^T U."""
    n = U.shape[0]
    Ui = np.zeros((n, n))
    for j in range(n):  # upper-triangular inverse, column by column
        Ui[j, j] = 1.0 / U[j, j]
        for i in range(j - 1, -1, -1):
            s = 0.0
            for k in range(i + 1, j + 1):
                s += U[i, k] * Ui[k, j]
            Ui[i, j] = -s / U[i, i]
    for i in range(n):
        for j in range(i, n):
            s = 0.0
            for k in range(j, n):
                s += Ui[i, k] * Ui[j, k]
            Ainv[i, j] = s
            Ainv[j, i] = s


# ---------------------------------------------------------------------- arm dynamics
@njit(cache=True)
def arm_terms(jR, jp, axis, mass, com, inertia, eeR, eep, gravity, min_eig, q, qd,
              p, R, J, Jdot, M, Minv, C, g, h, Lambda, Jbar, Gamma, eta, xd):
    """Every term of ``dynamics.Terms`` at (q, qd), written into the given arrays.

    Model (n joints, a serial chain; joint i's parent is joint i - 1, joint 0's the world):
        jR (n, 3, 3), jp (n, 3): joint placements in the parent joint's frame; axis (n, 3): the
        joint's unit rotation axis in its own frame; mass (n,), com (n, 3), inertia (n, 3, 3): the
        body of each joint (centre and inertia about it in the joint's frame); eeR (3, 3), eep (3,):
        end-effector frame in the last joint's frame; gravity (3,) [m/s^2]; min_eig: cut-off of
        the eigenvalues of J M^-1 J^T (see ``ArmDynamics``).
    Outputs as named in ``Terms``.
    """
    n = q.shape[0]
    Rw = np.eye(3)
    pw = np.zeros(3)
    S = np.zeros((n, 6))      # world motion axes
    Sd = np.zeros((n, 6))     # their time derivatives v_k x S_k
    V = np.zeros((n, 6))      # body velocities
    Ic = np.zeros((n, 6, 6))  # composite inertias (own first, summed below)
    Bc = np.zeros((n, 6, 6))  # composite body Coriolis matrices
    z = np.zeros(3)
    tmp = np.zeros(3)
    v = np.zeros(6)
    Rj = np.zeros((3, 3))
    for i in range(n):
        # oMi = oM_parent * placement * rot(axis, q_i)
        pw = pw + Rw @ jp[i]
        Rp = Rw @ jR[i]
        a = axis[i]
        cq, sq = math.cos(q[i]), math.sin(q[i])
        # Rodrigues: rot(a, q) = I cos q + sin q [a]x + (1 - cos q) a a^T
        for r in range(3):
            for s in range(3):
                Rj[r, s] = (1.0 - cq) * a[r] * a[s] + (cq if r == s else 0.0)
        Rj[0, 1] -= sq * a[2]
        Rj[1, 0] += sq * a[2]
        Rj[0, 2] += sq * a[1]
        Rj[2, 0] -= sq * a[1]
        Rj[1, 2] -= sq * a[0]
        Rj[2, 1] += sq * a[0]
        Rw = Rp @ Rj
        for r in range(3):
            z[r] = Rp[r, 0] * a[0] + Rp[r, 1] * a[1] + Rp[r, 2] * a[2]
        _cross(pw, z, tmp)  # a rotation about z through pw, at the origin: v = pw x z
        S[i, :3] = tmp
        S[i, 3:] = z
        for r in range(6):
            v[r] += S[i, r] * qd[i]
        V[i] = v
        _motion_cross(v, S[i], Sd[i])
        c = pw + Rw @ com[i]
        _spatial_inertia(mass[i], c, Rw @ inertia[i] @ Rw.T, Ic[i])
        # B(v) = 1/2 (crf(v) I - I crm(v) + X(I v)), X(f) w = w x* f
        Iv = Ic[i] @ v
        Bi = np.zeros((6, 6))
        e = np.zeros(6)
        col = np.zeros(6)
        for k in range(6):
            e[:] = 0.0
            e[k] = 1.0
            _force_cross(v, Ic[i][:, k], col)  # crf(v) I e_k
            Bi[:, k] += col
            _motion_cross(v, e, col)           # - I (v x e_k)
            Bi[:, k] -= Ic[i] @ col
            _force_cross(e, Iv, col)           # e_k x* (I v)
            Bi[:, k] += col
        Bc[i] = 0.5 * Bi
    for i in range(n - 2, -1, -1):
        Ic[i] += Ic[i + 1]
        Bc[i] += Bc[i + 1]
    a0 = np.zeros(6)
    a0[:3] = -gravity
    for j in range(n):
        g[j] = S[j] @ (Ic[j] @ a0)
        for k in range(n):
            m = max(j, k)
            M[j, k] = S[j] @ (Ic[m] @ S[k])
            C[j, k] = S[j] @ (Ic[m] @ Sd[k] + Bc[m] @ S[k])
    # End-effector: pose, LOCAL_WORLD_ALIGNED Jacobian and its time derivative.
    pe = pw + Rw @ eep
    R[:, :] = Rw @ eeR
    p[:] = pe
    vn = V[n - 1]
    _cross(vn[3:], pe, tmp)
    pe_dot = vn[:3] + tmp
    for k in range(n):
        _cross(S[k, 3:], pe, tmp)
        J[:3, k] = S[k, :3] + tmp
        J[3:, k] = S[k, 3:]
        _cross(Sd[k, 3:], pe, tmp)
        Jdot[:3, k] = Sd[k, :3] + tmp
        _cross(S[k, 3:], pe_dot, tmp)
        Jdot[:3, k] += tmp
        Jdot[3:, k] = Sd[k, 3:]
    h[:] = C @ qd + g
    xd[:] = J @ qd
    # Task space: M^-1 by Cholesky, Lambda = (J M^-1 J^T)^-1 with the eigenvalue cut-off.
    U = np.zeros((n, n))
    if not _cholesky_upper(M, U):
        return False
    _inverse_from_upper(U, Minv)
    MinvJt = Minv @ J.T
    A = J @ MinvJt
    U6 = np.zeros((6, 6))
    ok = _cholesky_upper(A, U6)
    if ok:
        _inverse_from_upper(U6, Lambda)
        ok = np.trace(Lambda) <= (1.0 / min_eig if min_eig > 0 else np.inf)
    if not ok:  # near a singularity (or not positive definite): cut the eigenvalues off
        w, Vv = np.linalg.eigh(0.5 * (A + A.T))
        X = Vv / np.sqrt(np.maximum(w, min_eig))
        Lambda[:, :] = X @ X.T
    Jbar[:, :] = MinvJt @ Lambda
    Gamma[:, :] = (Jbar.T @ C - Lambda @ Jdot) @ Jbar
    eta[:] = Jbar.T @ g
    return True


# ---------------------------------------------------------------------- control law
@njit(cache=True)
def log3(R, out):
    """Rotation vector (3,) of a rotation matrix (``pinocchio.log3``'s result). The angle comes from
    atan2(sin, cos), well conditioned up to pi (acos of the trace loses digits near 0 and pi)."""
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin(theta) axis
    s2 = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = math.atan2(0.5 * s2, c)
    if theta > math.pi - 1e-3:  # near pi the skew part vanishes: the axis from the symmetric part
        cc = min(max(c, -1.0), 1.0)
        for i in range(3):
            out[i] = math.sqrt(max((R[i, i] - cc) / (1.0 - cc), 0.0)) * theta
        # signs: the largest component positive relative to the skew part, the others from R's
        # symmetric off-diagonals (R + R^T = 2 (1 - cos) a a^T away from the diagonal)
        m = 0
        for i in range(3):
            if out[i] > out[m]:
                m = i
        sk = wx if m == 0 else (wy if m == 1 else wz)
        if sk < 0:
            out[m] = -out[m]
        for i in range(3):
            if i != m and (R[i, m] + R[m, i]) * out[m] < 0:
                out[i] = -out[i]
        return
    f = 0.5 * (1.0 + theta * theta / 6.0) if theta < 1e-4 else 0.5 * theta / (0.5 * s2)
    out[0] = f * wx
    out[1] = f * wy
    out[2] = f * wz


@njit(cache=True)
def osc_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd,
               p_d, R_d, v_d, a_d, force_axes, force_n, frame, f_ext, k, zeta, h_ff,
               gains, dt, posture, posture_k, posture_d, force_integral, tau_low, tau_high, u):
    """``TaskSpaceController.compute`` (see there for the law and the arguments); writes u (7,)
    and updates force_integral (3,) in place. gains = (kp, ki, damping [N s/m], integral limit [N])."""
    w = np.empty(6)
    dx = np.empty(6)
    for i in range(3):
        dx[i] = p_d[i] - p[i]
    log3(R_d @ R.T, dx[3:])
    for i in range(6):
        kd = 2.0 * zeta * math.sqrt(k[i] * max(Lambda[i, i], 1e-6))
        w[i] = k[i] * dx[i] + kd * (v_d[i] - xd[i]) + h_ff[i]
    nf = 0
    for i in range(3):
        nf += force_axes[i]
    if nf == 0:
        force_integral[:] = 0.0
        hc = Lambda @ a_d + Gamma @ v_d + eta + w
    else:
        Sm = np.zeros((3, 3))  # F diag(axes) F^T: projection on the force-controlled axes
        for i in range(3):
            for j in range(3):
                s = 0.0
                for a in range(3):
                    if force_axes[a]:
                        s += frame[i, a] * frame[j, a]
                Sm[i, j] = s
        Pa, Pv = a_d.copy(), v_d.copy()  # motion-subspace targets
        Pa[:3] -= Sm @ a_d[:3]
        Pv[:3] -= Sm @ v_d[:3]
        hc = Lambda @ Pa + Gamma @ Pv + eta + w
        kp, ki, damp, lim = gains[0], gains[1], gains[2], gains[3]
        err = Sm @ (force_n + f_ext)
        fi = np.minimum(np.maximum(force_integral + (ki * dt) * err, -lim), lim)
        force_integral[:] = Sm @ fi
        hc[:3] += Sm @ (force_n - damp * xd[:3] - w[:3]) + kp * err + force_integral
    tau0 = posture_k * (posture - q) - posture_d * qd
    tau = J.T @ (hc - Jbar.T @ tau0) + tau0
    clip(tau, tau_low, tau_high, u)


@njit(cache=True)
def clip(tau, low, high, out):
    """out = tau clipped to [low, high]; non-finite entries become zero (fail safe)."""
    for i in range(tau.shape[0]):
        x = tau[i]
        out[i] = 0.0 if not math.isfinite(x) else min(max(x, low[i]), high[i])


# ---------------------------------------------------------------------- forward model
@njit(cache=True)
def rls_step(W, P, forgetting, velocity, normal_force_n, f_measured, learn, f_hat):
    """Features, prediction and (if learn) one RLS step of ``forward_model.WrenchModel``, in place.

    Writes the prediction before the update into f_hat (3,); returns |f_measured - f_hat| [N].
    """
    n = W.shape[1]
    phi = np.empty(n)
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    fn, sp = abs(normal_force_n), max(speed, 1e-3)
    for i in range(3):
        phi[i] = fn * (velocity[i] / sp)
        phi[3 + i] = velocity[i]
    phi[6] = 1.0
    err = np.empty(3)
    for r in range(3):
        s = 0.0
        for j in range(n):
            s += W[r, j] * phi[j]
        f_hat[r] = s
        err[r] = f_measured[r] - s
    if learn:
        Pphi = P @ phi
        gain = Pphi / (forgetting + phi @ Pphi)
        for r in range(3):
            for j in range(n):
                W[r, j] += err[r] * gain[j]
        A = np.empty((n, n))
        for i in range(n):
            for j in range(n):
                A[i, j] = (P[i, j] - gain[i] * Pphi[j]) / forgetting
        for i in range(n):
            for j in range(n):
                P[i, j] = 0.5 * (A[i, j] + A[j, i])
    return math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)
