"""The compiled control step (numba): *the* step of a trial, from the joint state to the record's row.

``run_steps`` runs up to ``max_steps`` steps of a trial, each:

    checks (timeout, faults, what Python must do first) -> the reference (plan, hold, search,
    reflex) -> ``mj_step1`` -> the arm's terms from MuJoCo's computation of the step (``terms``)
    -> the forward model and both laws, blended (Eq. 6) -> ``mj_step2`` -> detection -> the
    segment's end -> the record's row.

It stops (``reason``) before a step Python must prepare (a plan window or a press is due, the
plan ends, the noise block or the record is used up, the trial ends) and after a step whose
detector found what Python completes (first touch, a detection to gate, a reflex): that step is
finished (segment end, row) at the start of the next call. Python (``trial.Trial``) does only
what happens between steps; nothing here is written twice.

The arm's dynamics come from MuJoCo: ``mj_step1`` computes positions, velocities, the mass
matrix's factorisation and the bias forces C qd + g of the state, ``mj_jacSite``/``mj_jacDot`` the
end-effector Jacobian and its derivative, ``mj_solveM`` M^-1 J^T; ``task_space`` adds the
operational-space algebra (Lambda with an eigenvalue cut-off, Jbar, the bias wrench). Pinocchio is
the independent reference in the tests.

State crosses between Python and here as numpy structured arrays (``STEP``, ``LAW``, ``TERMS``,
``DETECT``): named fields, one owner. Compiled code is cached on disk (``cache=True``): next to
this module, or in ``NUMBA_CACHE_DIR`` (set below to a user cache directory when the package's
own is read-only). Every compiled function lives in this one file: numba invalidates a cached
function when its own file changes, not when a file it calls into does.
"""

from __future__ import annotations

import math
import os
import pathlib
import tempfile


def _cache_dir_fallback() -> None:
    """Point numba's cache at a writable directory when the package's own is read-only (an
    installed wheel in a system site-packages)."""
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

# The step's functions are compiled as callees of run_steps only, so without the CPython and cfunc
# wrappers numba would otherwise build for each function and signature (~5 s of a first start's
# ~27 s compile). Tests call them through jitted shims (tests/step_calls.py).
_in_step = njit(cache=True, no_cpython_wrapper=True, no_cfunc_wrapper=True)
# The few-line loops of linear algebra are inlined into their callers (numba's IR), not compiled
# once per argument layout (24 compiles of ~0.2 s each).
_inlined = njit(no_cpython_wrapper=True, no_cfunc_wrapper=True, inline="always")

N = 7  # the arm's joints

# ---------------------------------------------------------------------- the named state
#: A trial's step state (one record): what the loop reads, keeps and reports.
STEP = np.dtype([
    # clock and limits
    ("t", "f8"), ("dt", "f8"), ("timeout", "f8"), ("max_sat", "f8"), ("max_speed2", "f8"),
    ("min_eig", "f8"), ("max_inertia", "f8"), ("late_limit", "f8"),
    # the segment
    ("seg_start", "f8"), ("seg_p0", "f8", (3,)), ("seg_dir", "f8", (3,)), ("t_end", "f8"), ("plan_dt", "f8"),
    ("plan_last", "i8"), ("s_total", "f8"), ("duration", "f8"), ("advance", "i8"),
    ("window_t", "f8"), ("press_t", "f8"), ("contact_t", "f8"), ("stable", "f8"),
    # the reference: its mode (REF_), path position [m], the late search's and the reflex's state
    ("ref", "i8"), ("s", "f8"), ("p_hold", "f8", (3,)), ("v_approach", "f8"),
    ("ext_s", "f8"), ("ext_v", "f8"), ("ext_t0", "f8"), ("reflex_s", "f8"), ("past", "f8"),
    # alpha's ramp (controller.Activation): a0 -> a1 from t0 over ramp [s]
    ("a0", "f8"), ("a1", "f8"), ("t0", "f8"), ("ramp", "f8"),
    # the law's target for the segment and contacts made; the tool's turn along the segment (SLERP
    # with the path position: R_d = R0 Rot(rot_axis, rot_rate s), rot_axis in R0's frame, omega_dir
    # = R0 rot_axis in the world's; rot_rate [rad/m], 0: no turn)
    # force_axes: each frame column's weight in force control (1 on, 0 off; a released contact's
    # column, where fade is 1, falls linearly from 1 to 0 over fade_T [s] from its fade_t0: the
    # blend from its force law to the motion law, as alpha's between the laws)
    ("R_d", "f8", (3, 3)), ("force_axes", "f8", (3,)), ("force_n", "f8", (3,)), ("frame", "f8", (3, 3)),
    ("fade", "f8", (3,)), ("fade_t0", "f8", (3,)), ("fade_T", "f8"),
    ("R0", "f8", (3, 3)), ("rot_axis", "f8", (3,)), ("omega_dir", "f8", (3,)), ("rot_rate", "f8"),
    # contact mode and what runs
    ("in_contact", "?"), ("free", "?"), ("detector", "?"), ("use_fm", "?"), ("use_noise", "?"),
    ("reflex_armed", "?"), ("reflex_lag", "f8"), ("reflex_fresh", "f8"),
    # forward model (forward_model.ForwardModel): its mode's updates and the adaptation
    ("n_updates", "i8"), ("min_updates", "i8"), ("forgetting", "f8"), ("err_f", "f8"), ("scale", "f8"),
    ("fm_tau", "f8"), ("err_low", "f8"), ("err_high", "f8"), ("max_scale", "f8"), ("mu_max", "f8"),
    ("ff_speed", "f8"),
    # phase ids (cc_viz.control.phases), for the record
    ("ph_default", "i8"), ("ph_blending", "i8"), ("ph_transition", "i8"), ("ph_contact", "i8"),
    # kept step to step
    ("f_true", "f8", (3,)), ("sat_steps", "i8"), ("noise_i", "i8"), ("rec_k", "i8"), ("in_transition", "f8"),
    ("f_before", "f8", (3,)), ("f_contact", "f8", (3,)),
    # this step's values (after a stop inside a step: that step's)
    ("q", "f8", (N,)), ("qd", "f8", (N,)), ("p_ref", "f8", (3,)), ("v_d", "f8", (6,)), ("a_d", "f8", (6,)),
    ("v", "f8"), ("a_path", "f8"), ("alpha", "f8"), ("f_meas", "f8", (3,)), ("f_hat", "f8", (3,)),
    ("h_ff", "f8", (6,)), ("u", "f8", (N,)), ("u2", "f8", (N,)), ("saturated_at", "f8", (N,)),
    # the stiffness applied [N/m x3, Nm/rad x3]: the blended laws' (the record's), the transition law's
    ("stiffness", "f8", (6,)), ("stiffness2", "f8", (6,)),
    # the call: asked, done, why it stopped
    ("max_steps", "i8"), ("steps", "i8"), ("reason", "i8"), ("events", "i8"), ("deferred", "i8"),
    ("deferrable", "i8"), ("pending", "?"), ("fault", "i8"), ("speed2", "f8"), ("planned", "?"),
])

#: One impedance law's constants and state (controller.TaskSpaceController): [default, transition].
LAW = np.dtype([
    ("stiffness", "f8", (6,)), ("zeta", "f8"), ("kp", "f8"), ("ki", "f8"), ("damping", "f8"),
    ("integral_limit", "f8"), ("posture_k", "f8"), ("posture_d", "f8"), ("posture", "f8", (N,)),
    ("tau_low", "f8", (N,)), ("tau_high", "f8", (N,)), ("integral", "f8", (3,)),
])

#: The arm's terms at the step's state (from MuJoCo; the tool's pose at the encoders' reading),
#: the true position and joint angles (for the record only: judging), and scratch.
TERMS = np.dtype([
    ("p_true", "f8", (3,)), ("q_true", "f8", (N,)), ("p", "f8", (3,)), ("R", "f8", (3, 3)), ("J", "f8", (6, N)), ("Jdot", "f8", (6, N)), ("h", "f8", (N,)),
    ("JMinv", "f8", (6, N)), ("Lambda", "f8", (6, 6)), ("Jbar", "f8", (N, 6)), ("xd", "f8", (6,)),
    ("bias", "f8", (6,)), ("A", "f8", (6, 6)), ("U", "f8", (6, 6)), ("Ui", "f8", (6, 6)),
])


def detect_dtype(n_median: int, n_impact: int, n_lookback: int) -> np.dtype:
    """The detector's state (``detection.Detector``) with these window lengths [steps]."""
    return np.dtype([
        ("f_filt", "f8"), ("f_base", "f8"), ("p", "f8"), ("p0", "f8"), ("has_p0", "?"), ("p_in", "f8"), ("touch_p", "f8"),
        ("above", "f8"), ("f_k", "i8"), ("v_k", "i8"), ("touched", "?"), ("contact", "?"), ("cand", "?"),
        ("peak", "f8"), ("impact", "f8"), ("touch_t", "f8"), ("touch_v", "f8"), ("held", "f8"), ("blocked", "?"),
        ("v_along", "f8"), ("k_filt", "f8"), ("k_base", "f8"), ("touch_level", "f8"), ("threshold", "f8"),
        ("high", "f8"), ("slide", "f8"), ("confirm", "f8"), ("debounce", "f8"), ("window", "f8"),
        ("travel", "f8"), ("n_median", "i8"), ("dir", "f8", (3,)), ("into", "f8", (3,)),
        ("raw", "f8", (n_impact,)), ("speeds", "f8", (n_lookback,)),
        ("last", "f8", (n_median,)), ("ordered", "f8", (n_impact,)),  # scratch
    ])


# The rotational damping is critical for at most this inertia [kg m^2] (the ready pose's is ~0.04):
# near the wrist's singularity Lambda's diagonal grows through its coupling and the gain it gives
# is more than the 1 ms step integrates on the light wrist joints (a 35 deg tilt with joint 6 at
# 3.15 rad: joints 5 and 7 swung between their torque limits every step, trial aborted).
ROT_DAMPED_INERTIA = 0.1

# Reference modes, segment ends, stop reasons, detector events.
REF_PLAN, REF_HOLD, REF_SEARCH, REF_REFLEX = 0, 1, 2, 3
ADVANCE_NONE, ADVANCE_CONTACT, ADVANCE_DURATION, ADVANCE_PLAN_END = 0, 1, 2, 3
(R_MAX_STEPS, R_ROWS, R_TIMEOUT, R_LATE, R_FAULT, R_SATURATED, R_WINDOW, R_PRESS, R_PLAN_END, R_NOISE, R_REACH,
 R_EVENTS, R_SEGMENT_END) = range(13)
EV_TOUCH, EV_UNTOUCH, EV_PEAK, EV_IMPACT, EV_CANDIDATE, EV_REJECT, EV_CLEAR, EV_REFLEX = 1, 2, 4, 8, 16, 32, 64, 128


# ---------------------------------------------------------------------- small linear algebra
# Loops: numba's ``@`` calls BLAS, ~1 us a call at these sizes.
@_inlined
def _mv(A, x, out):
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s


@_inlined
def _mm(A, B, out):
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@_inlined
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


@_inlined
def _fill(a, x):
    """a[:] = x for a 1-d array, as a loop (array expressions cost compile time, each anew)."""
    for i in range(a.shape[0]):
        a[i] = x


@_inlined
def _copy(a, b):
    """a[:] = b for 1-d arrays of one length, as a loop."""
    for i in range(a.shape[0]):
        a[i] = b[i]


@_inlined
def _max(a):
    """np.max of a 1-d array (NaN propagates), as a loop."""
    m = a[0]
    for i in range(1, a.shape[0]):
        x = a[i]
        if x > m or x != x:
            m = x
            if x != x:
                return x
    return m


@_in_step
def _cholesky_upper(A, U):
    """A = U^T U from A's upper triangle; False if A is not positive definite (or NaN)."""
    n = A.shape[0]
    for i in range(n):
        for j in range(i):
            U[i, j] = 0.0
        for j in range(i, n):
            s = A[i, j]
            for k in range(i):
                s -= U[k, i] * U[k, j]
            if i == j:
                if not s > 0.0:
                    return False
                U[i, i] = math.sqrt(s)
            else:
                U[i, j] = s / U[i, i]
    return True


@_in_step
def _inverse_from_upper(U, Ainv, Ui):
    """A^-1 = U^-1 U^-T (exactly symmetric) for A = U^T U; Ui: workspace."""
    n = U.shape[0]
    for i in range(n):
        _fill(Ui[i], 0.0)
    for j in range(n):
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


@_in_step
def log3(R, out):
    """Rotation vector (3,) of a rotation matrix (``pinocchio.log3``'s result), the angle from
    atan2(sin, cos): well conditioned up to pi."""
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]  # 2 sin(theta) axis
    s2 = math.sqrt(wx * wx + wy * wy + wz * wz)
    c = 0.5 * (R[0, 0] + R[1, 1] + R[2, 2] - 1.0)
    theta = math.atan2(0.5 * s2, c)
    if theta > math.pi - 1e-3:  # near pi the skew part vanishes: the axis from the symmetric part
        cc = min(max(c, -1.0), 1.0)
        for i in range(3):
            out[i] = math.sqrt(max((R[i, i] - cc) / (1.0 - cc), 0.0)) * theta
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


@_in_step
def clip(tau, low, high, out):
    """out = tau clipped to [low, high]; non-finite entries become zero (fail safe)."""
    for i in range(tau.shape[0]):
        x = tau[i]
        out[i] = 0.0 if not math.isfinite(x) else min(max(x, low[i]), high[i])


@njit(cache=True)
def ramp_value(a0, a1, t0, T, t):
    """Alpha's linear ramp (``controller.Activation``) at time t [s]."""
    u = 1.0
    if T > 0:
        u = (t - t0) / T
        u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return a0 + (a1 - a0) * u


# ---------------------------------------------------------------------- the arm's terms
@_in_step
def task_space(T, qd, min_eig):
    """The operational-space terms from J, Jdot, h = C qd + g and JMinv = J M^-1 in T:
    Lambda = (J M^-1 J^T)^-1 (eigenvalues of J M^-1 J^T cut off below min_eig [1/kg], so Lambda
    stays bounded near singular poses), Jbar = M^-1 J^T Lambda (the dynamically consistent
    inverse), xd = J qd and the bias wrench Jbar^T h - Lambda Jdot qd. False if not finite."""
    J, JMinv, A, Lam, Jbar = T.J, T.JMinv, T.A, T.Lambda, T.Jbar
    for r in range(6):
        for c in range(6):
            A[r, c] = _dot(J[r], JMinv[c])
    ok = _cholesky_upper(A, T.U)
    if ok:
        _inverse_from_upper(T.U, Lam, T.Ui)
        ok = _trace6(Lam) <= (1.0 / min_eig if min_eig > 0 else np.inf)  # trace bounds the largest eigenvalue
    if not ok:
        for r in range(6):
            for c in range(6):
                if not math.isfinite(A[r, c]):
                    return False
        for r in range(6):  # (loops, not array expressions: each of those costs compile time)
            for c in range(6):
                T.U[r, c] = 0.5 * (A[r, c] + A[c, r])
        w, V = np.linalg.eigh(T.U)
        for r in range(6):
            for c in range(6):
                v = 0.0
                for k in range(6):
                    v += V[r, k] * V[c, k] / max(w[k], min_eig)
                Lam[r, c] = v
    for r in range(N):
        for c in range(6):
            s = 0.0
            for k in range(6):
                s += JMinv[k, r] * Lam[k, c]
            Jbar[r, c] = s
    jdq = np.empty(6)
    _mv(J, qd, T.xd)
    _mv(T.Jdot, qd, jdq)
    for i in range(6):
        s = 0.0
        for r in range(N):
            s += Jbar[r, i] * T.h[r]
        T.bias[i] = s - _dot(Lam[i], jdq)
    return True


@_in_step
def _at_encoders(T, q_meas, q):
    """The tool's pose where the encoders q_meas say the arm is, from MuJoCo's at the state q:
    p + J_p dq and (I + [J_r dq]x) R (first order: |dq| ~ 1e-5 rad leaves ~1e-10). M, the bias
    forces and J stay MuJoCo's at q: they change by a relative ~1e-5 over dq."""
    dq, w = np.empty(N), np.empty(3)
    for c in range(N):
        dq[c] = q_meas[c] - q[c]
    for i in range(3):
        T.p[i] += _dot(T.J[i], dq)
        w[i] = _dot(T.J[3 + i], dq)
    R = T.R.copy()
    for j in range(3):
        T.R[0, j] += w[1] * R[2, j] - w[2] * R[1, j]
        T.R[1, j] += w[2] * R[0, j] - w[0] * R[2, j]
        T.R[2, j] += w[0] * R[1, j] - w[1] * R[0, j]


@_in_step
def arm_terms(sim, st, T):
    """The arm's terms at the state ``mj_step1`` just computed (``task_space``); False if not finite."""
    fns, views = sim
    _, _, jac_site, jac_dot, solve_m, m, d, ee_site, ee_body = fns
    qpos, qvel, ctrl, qfrc_bias, site_xpos, site_xmat, ft_R, ft_f, jac, jacd = views
    s = st[0]
    jac_site(m, d, jac[:3].ctypes.data, jac[3:].ctypes.data, ee_site)
    for i in range(3):
        T.p[i] = T.p_true[i] = site_xpos[ee_site, i]
        for j in range(3):
            T.R[i, j] = site_xmat[ee_site, 3 * i + j]
    jac_dot(m, d, jacd[:3].ctypes.data, jacd[3:].ctypes.data, T.p.ctypes.data, ee_body)
    for r in range(6):
        for c in range(N):
            T.J[r, c] = jac[r, c]
            T.Jdot[r, c] = jacd[r, c]
    for i in range(N):
        T.h[i] = qfrc_bias[i]
    for i in range(N):
        T.q_true[i] = qpos[i]
    if s.use_noise:
        _at_encoders(T, s.q, qpos)
    solve_m(m, d, T.JMinv.ctypes.data, T.J.ctypes.data, 6)  # J M^-1, row by row (M symmetric)
    return task_space(T, s.qd, s.min_eig)


# ---------------------------------------------------------------------- the control law
@_inlined
def _force_projection(s, weighted, S):
    """S = F diag(w) F^T (F: s.frame): with ``weighted``, w is each column's weight s.force_axes,
    else 1 where that weight is not 0 (the axes in force control at all)."""
    for i in range(3):
        for j in range(3):
            v = 0.0
            for a in range(3):
                if weighted:
                    v += s.frame[i, a] * s.frame[j, a] * s.force_axes[a]
                elif s.force_axes[a] != 0.0:
                    v += s.frame[i, a] * s.frame[j, a]
            S[i, j] = v


@_in_step
def _force_control(s, T, L, Sm, w, hc):
    """The force-controlled axes' part of h_c (Sm: the projection on them, each axis weighted by
    s.force_axes; w: the impedance's wrench, replaced there in that share): feed-forward force,
    P + I on the measured force, damping; updates L's force integral (kept on the axes in full: a
    fading axis's share of it fades with the axis's weight)."""
    t3, err, fi = np.empty(3), np.empty(3), np.empty(3)
    Sb = np.empty((3, 3))
    for i in range(3):
        t3[i] = s.force_n[i] + s.f_meas[i]  # the tool applies -f_meas
    _mv(Sm, t3, err)
    c = L.ki * s.dt
    for i in range(3):  # np.minimum / np.maximum: NaN stays NaN
        fi[i] = np.minimum(np.maximum(L.integral[i] + c * err[i], -L.integral_limit), L.integral_limit)
    _force_projection(s, False, Sb)
    _mv(Sb, fi, L.integral)
    for i in range(3):
        fi[i] = s.force_n[i] - L.damping * T.xd[i] - w[i]
    _mv(Sm, fi, t3)
    for i in range(3):
        hc[i] += t3[i] + L.kp * err[i] + L.integral[i]
    for a in range(3):  # a fading axis: only its weight's share of the integral
        if s.force_axes[a] != 0.0 and s.force_axes[a] != 1.0:
            ci = (1.0 - s.force_axes[a]) * (s.frame[0, a] * L.integral[0] + s.frame[1, a] * L.integral[1]
                                            + s.frame[2, a] * L.integral[2])
            for i in range(3):
                hc[i] -= ci * s.frame[i, a]


@_in_step
def law_torque(s, T, L, scale, out, k_out):
    """Eqs. 2-3 for one law L (a ``LAW`` record) towards the step's reference in s, its
    translational stiffness times scale; writes the clipped torques into out, the stiffness it
    applied (6,) [N/m x3, Nm/rad x3] into k_out, and updates L's force integral.
    Force-controlled axes (s.force_axes in s.frame) track s.force_n instead of a position:
    feed-forward force, P + I on the measured force, damping; the rest is

        h_c = Lambda P xdd_d + (Jbar^T h - Lambda Jdot qd) + K dx + D (xd_d - xd) + h_ff
        u   = J^T h_c + (I - J^T Jbar^T) (tau_posture + h)   (h's null-space part too: design.md)."""
    dx, w, la, hc, y = np.empty(6), np.empty(6), np.empty(6), np.empty(6), np.empty(6)
    E, Sm = np.empty((3, 3)), np.empty((3, 3))
    Pa, t3 = np.empty(6), np.empty(3)
    tau0, tau = np.empty(N), np.empty(N)
    for i in range(3):
        dx[i] = s.p_ref[i] - T.p[i]
    _mm(s.R_d, T.R.T, E)
    log3(E, dx[3:])
    for i in range(6):
        stiff = L.stiffness[i] * scale if i < 3 else L.stiffness[i]
        k_out[i] = stiff
        kd = 2.0 * L.zeta * math.sqrt(stiff * max(T.Lambda[i, i] if i < 3 else min(T.Lambda[i, i], ROT_DAMPED_INERTIA), 1e-6))
        w[i] = stiff * dx[i] + kd * (s.v_d[i] - T.xd[i]) + s.h_ff[i]
    _copy(Pa, s.a_d)
    nf = s.force_axes[0] + s.force_axes[1] + s.force_axes[2]
    if nf != 0.0:
        _force_projection(s, True, Sm)
        _mv(Sm, s.a_d[:3], t3)
        for i in range(3):
            Pa[i] -= t3[i]
    _mv(T.Lambda, Pa, la)
    for i in range(6):
        hc[i] = la[i] + T.bias[i] + w[i]
    if nf == 0.0:
        _fill(L.integral, 0.0)
    else:
        _force_control(s, T, L, Sm, w, hc)
    for i in range(N):  # the posture term, and the bias forces' part in the null space (below)
        tau0[i] = L.posture_k * (L.posture[i] - s.q[i]) - L.posture_d * s.qd[i] + T.h[i]
    for i in range(6):
        y[i] = hc[i] - _dot(T.Jbar[:, i], tau0)
    for i in range(N):
        tau[i] = _dot(T.J[:, i], y) + tau0[i]
    clip(tau, L.tau_low, L.tau_high, out)


@_in_step
def control(s, law, T, W, P):
    """The step's torques into s.u (Eq. 6: the default law's and the transition law's, blended
    by s.alpha) after the forward model's step, the stiffness they applied into s.stiffness
    (blended alike); True if one is saturated."""
    scale = 1.0
    if s.use_fm:
        learn = s.free and s.alpha == 0.0  # learn only while no contact change is expected
        if learn:
            s.n_updates += 1
        normal = 0.0  # |force| summed over the force-controlled directions (the contact normals)
        for a in range(3):
            if s.force_axes[a] != 0.0:
                normal += abs(s.frame[0, a] * s.f_meas[0] + s.frame[1, a] * s.f_meas[1] + s.frame[2, a] * s.f_meas[2])
        err = rls_step(W, P, s.forgetting, T.xd[:3], normal, s.f_meas, learn, s.f_hat)
        a = min(s.dt / s.fm_tau, 1.0)
        s.err_f += a * (err - s.err_f)
        ramp = min(max((s.err_f - s.err_low) / (s.err_high - s.err_low), 0.0), 1.0)
        s.scale += a * (1.0 + (s.max_scale - 1.0) * ramp - s.scale)
        scale = s.scale
        if s.n_updates < s.min_updates:
            _fill(s.f_hat, 0.0)
        _coulomb(s, normal)
        _feed_forward(s, normal)
    else:
        _fill(s.f_hat, 0.0)
        _fill(s.h_ff, 0.0)
    if s.alpha < 1.0:
        law_torque(s, T, law[0], scale, s.u, s.stiffness)
    if s.alpha > 0.0:
        law_torque(s, T, law[1], 1.0, s.u2, s.stiffness2)
        if s.alpha >= 1.0:
            _copy(s.u, s.u2)
            _copy(s.stiffness, s.stiffness2)
        else:
            for i in range(N):
                s.u[i] = (1.0 - s.alpha) * s.u[i] + s.alpha * s.u2[i]
            for i in range(6):
                s.stiffness[i] = (1.0 - s.alpha) * s.stiffness[i] + s.alpha * s.stiffness2[i]
    saturated = False
    for i in range(N):
        if abs(s.u[i]) >= s.saturated_at[i]:
            saturated = True
    return saturated


@_in_step
def _off_force_axes(s, x):
    """x (3,) without its components along the force-controlled directions (s.frame's columns
    where s.force_axes), in place: (I - S) x."""
    for a in range(3):
        if s.force_axes[a] != 0.0:
            c = s.frame[0, a] * x[0] + s.frame[1, a] * x[1] + s.frame[2, a] * x[2]
            for i in range(3):
                x[i] -= c * s.frame[i, a]


@_in_step
def _coulomb(s, normal):
    """The prediction's part off the force-controlled directions (the existing contacts' friction)
    limited to mu_max times their force ``normal`` [N]: what a model predicts beyond is its
    extrapolation (a direction it never slid in, a bounce), which the detector must not subtract."""
    t = np.empty(3)
    for i in range(3):
        t[i] = s.f_hat[i]
    _off_force_axes(s, t)
    size, limit = math.sqrt(_dot(t, t)), s.mu_max * normal
    if size > limit:
        for i in range(3):
            s.f_hat[i] -= t[i] * (1.0 - limit / size)


@_in_step
def _feed_forward(s, normal):
    """h_ff: the existing contacts' predicted friction against the reference's motion, cancelled.
    Friction opposes the sliding, so only the prediction's part against the reference velocity
    off the force-controlled directions counts (at most mu_max |f_n|); it fades in with the
    reference speed up to ff_speed: a hold gets none, a mode switch no push the model guessed."""
    _fill(s.h_ff, 0.0)
    if not s.in_contact:
        return
    v = np.empty(3)
    for i in range(3):
        v[i] = s.v_d[i]
    _off_force_axes(s, v)
    speed = math.sqrt(_dot(v, v))
    if speed <= 1e-9:
        return
    against = -_dot(s.f_hat, v) / speed  # [N], > 0 resists the motion
    if against <= 0.0:
        return
    size = min(against, s.mu_max * normal) * min(speed / s.ff_speed, 1.0)
    for i in range(3):
        s.h_ff[i] = size * v[i] / speed


@_in_step
def rls_step(W, P, forgetting, velocity, normal_force_n, f_measured, learn, f_hat):
    """The forward model's features, prediction (into f_hat, before the update) and, if learn,
    one recursive-least-squares step of W (3, 7) and P (7, 7) in place; returns |f - f_hat| [N].
    Features: |normal force| times the unit velocity (Coulomb friction), the velocity (viscous), 1."""
    n = W.shape[1]
    phi, err, Pphi, gain = np.empty(n), np.empty(3), np.empty(n), np.empty(n)
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    fn, sp = abs(normal_force_n), max(speed, 1e-3)
    for i in range(3):
        phi[i] = fn * (velocity[i] / sp)
        phi[3 + i] = velocity[i]
    phi[6] = 1.0
    for r in range(3):
        f_hat[r] = _dot(W[r], phi)
        err[r] = f_measured[r] - f_hat[r]
    if learn:
        _mv(P, phi, Pphi)
        denominator = forgetting + _dot(phi, Pphi)
        for j in range(n):
            gain[j] = Pphi[j] / denominator
        for r in range(3):
            for j in range(n):
                W[r, j] += err[r] * gain[j]
        for i in range(n):
            for j in range(i, n):
                a = 0.5 * ((P[i, j] - gain[i] * Pphi[j]) + (P[j, i] - gain[j] * Pphi[i])) / forgetting
                P[i, j] = a
                P[j, i] = a
    return math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)


# ---------------------------------------------------------------------- contact detection
@_in_step
def _median(a):
    """a[len(a) // 2] once a is sorted in place (ascending, NaN last): an insertion sort, for
    these few samples ~10x faster than np.sort."""
    for i in range(1, a.shape[0]):
        x = a[i]
        j = i - 1
        while j >= 0 and (x < a[j] or (a[j] != a[j] and x == x)):
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x
    return a[a.shape[0] // 2]


@_in_step
def detect_step(D, s, T):
    """One step of ``detection.Detector`` (its rules are documented there) after the physics
    step; returns the EV_ bits of what Python completes (noise draws, the gate, the logs).
    The force tested is f_meas - f_hat while in contact (else f_meas); s.f_before (the
    correction before this contact) follows while the segment is free and nothing touched;
    the impact is measured on f_meas + f_before."""
    fc, ft = np.empty(3), np.empty(3)
    for i in range(3):
        fc[i] = s.f_meas[i] - s.f_hat[i] if s.in_contact else s.f_meas[i]
    if s.free and not D.touched:
        for i in range(3):
            s.f_before[i] = fc[i] - s.f_meas[i]
    D.v_along = _dot(T.xd[:3], D.dir)
    D.p = _dot(T.p, D.dir)
    D.p_in = _dot(T.p, D.into)
    for i in range(3):
        ft[i] = s.f_meas[i] + s.f_before[i]
    if not D.has_p0:
        D.p0, D.has_p0 = D.p, True
    events = _measure(D, s, -_dot(ft, D.dir))
    if D.contact:
        return events
    return events | _detect(D, s, -_dot(fc, D.dir))


@_in_step
def _measure(D, s, f_along):
    """The force along the motion f_along [N] into the filters; first touch (and a touch that was
    none), the peak and the impact force."""
    events = 0
    n_imp, n_look, n_med = D.raw.shape[0], D.speeds.shape[0], D.n_median
    k = D.f_k % n_imp
    D.raw[k] = f_along
    D.f_k += 1
    for j in range(n_med):
        D.last[j] = D.raw[(k - n_med + 1 + j) % n_imp]
    D.f_filt += (_median(D.last) - D.f_filt) * D.k_filt
    rise = D.f_filt - D.f_base
    if not D.contact:
        if not D.touched:
            D.speeds[D.v_k % n_look] = D.v_along
            D.v_k += 1
            if rise > D.touch_level:
                D.touch_t, D.touch_v = s.t, _max(D.speeds)
                _copy(D.ordered, D.raw)
                D.impact = _median(D.ordered) - D.f_base
                D.touched, D.touch_p = True, D.p_in
                events |= EV_TOUCH
            elif s.in_contact and D.v_along >= 0.5 * s.v:
                D.f_base += (D.f_filt - D.f_base) * D.k_base
        elif math.isnan(D.above) and D.p_in - D.touch_p > D.travel:
            D.touched = False
            b = D.f_base + rise
            D.f_base = b if b < D.f_filt else D.f_filt
            D.touch_t = D.touch_v = D.impact = np.nan
            events |= EV_UNTOUCH
    if rise > D.peak:
        D.peak = rise
        events |= EV_PEAK
    if D.touched and s.t <= D.touch_t + D.window + n_imp // 2 * s.dt:
        _copy(D.ordered, D.raw)
        r = _median(D.ordered) - D.f_base
        if r > D.impact:
            D.impact = r
        events |= EV_IMPACT
    return events


@_in_step
def _detect(D, s, along):
    """A debounced force along the motion [N] (existing contacts' prediction removed) that stops
    the tool: a candidate for Python's gate; a refused one; the reflex."""
    events, t = 0, s.t
    stopped = not s.in_contact or (s.v > 1e-3 and D.v_along < 0.5 * s.v)
    blocked = along > D.high * D.threshold
    at_start = s.in_contact and D.has_p0 and D.p - D.p0 < D.slide
    if at_start and not blocked:
        D.above = np.nan
        return _reflex(D, s, at_start)
    if along > D.threshold and stopped:
        if math.isnan(D.above):
            D.above = t
        held = t - D.above
        if held >= (D.confirm if at_start else D.debounce):
            D.held, D.blocked = held, blocked
            events |= EV_CANDIDATE
        return events | _reflex(D, s, at_start)
    if not math.isnan(D.above) and t - D.above >= D.debounce:
        events |= EV_REJECT
    D.above = np.nan
    if D.cand:
        D.cand = False
        events |= EV_CLEAR
    return events | _reflex(D, s, at_start)


@_in_step
def _reflex(D, s, at_start):
    """EV_REFLEX: a fresh touch before the blend into the low gains is complete (a contact the
    plan did not expect there); while sliding on earlier contacts the tool must also lag the path
    (friction can look like a touch; an obstacle slows the tool at once)."""
    if (s.reflex_armed and s.alpha < 1.0 and D.touched and s.t - D.touch_t <= s.reflex_fresh
            and (not s.in_contact or (D.v_along < s.reflex_lag * s.v and not at_start))):
        return EV_REFLEX
    return 0


# ---------------------------------------------------------------------- the record
@_in_step
def record_row(rows, prev_v, s, T):
    """Row s.rec_k of ``records.Recorder``'s per-step columns (its FIELDS' order without the
    known ones: p_cmd 3, p 3, v_cmd, v_plan, v, a, force 3, alpha, phase, q 7, stiffness 6)."""
    row = rows[s.rec_k]
    for i in range(3):  # (loops: slice assignments cost compile time)
        row[i] = s.p_ref[i]
        row[3 + i] = T.p_true[i]  # the record is the truth (judging), the law used T.p
    row[6] = row[7] = s.v
    v = T.xd[:3]
    row[8] = math.sqrt(_dot(v, v))
    if s.rec_k:
        for i in range(3):
            prev_v[i] = v[i] - prev_v[i]
        row[9] = math.sqrt(_dot(prev_v, prev_v)) / s.dt
    else:
        row[9] = 0.0
    for i in range(3):
        row[10 + i] = -s.f_true[i]
    row[13] = s.alpha
    row[14] = (s.ph_contact if not s.free else s.ph_transition if s.alpha >= 1.0 else
               s.ph_blending if s.alpha > 0.0 else s.ph_default)
    for i in range(N):
        row[15 + i] = T.q_true[i]
    for i in range(6):
        row[22 + i] = s.stiffness[i]
    for i in range(3):
        prev_v[i] = v[i]
    s.rec_k += 1
    if s.alpha > 0.0:
        s.in_transition += s.dt


# ---------------------------------------------------------------------- the step
@_in_step
def joint_fault(q, qd, max_speed2):
    """1 if an angle or speed is not finite, 2 if |qd|^2 > max_speed2, else 0; and |qd|^2."""
    qq, speed2 = 0.0, 0.0
    for i in range(q.shape[0]):
        qq += q[i] * q[i]
        speed2 += qd[i] * qd[i]
    if not (math.isfinite(qq) and math.isfinite(speed2)):
        return 1, speed2
    return (2 if speed2 > max_speed2 else 0), speed2


@_in_step
def _before(s, views, noise, rows):
    """Why this step cannot run here (an R_ reason), or -1: the checks in their order."""
    qpos, qvel = views[0], views[1]
    if s.rec_k >= rows.shape[0]:
        return R_ROWS
    if s.t > s.timeout:
        return R_TIMEOUT
    if _past(s) > s.late_limit:
        return R_LATE
    if s.use_noise and s.noise_i >= noise.shape[0]:
        return R_NOISE
    for i in range(N):  # the encoders (their noise: the step's row of the noise block, after the F/T's)
        s.q[i] = qpos[i] + (noise[s.noise_i, 3 + i] if s.use_noise else 0.0)
        s.qd[i] = qvel[i]
    s.fault, s.speed2 = joint_fault(s.q, s.qd, s.max_speed2)
    if s.fault:
        return R_FAULT
    if s.sat_steps * s.dt >= s.max_sat:
        return R_SATURATED
    tau = s.t - s.seg_start
    if s.window_t <= tau + 1e-12:
        return R_WINDOW
    if s.t >= s.press_t:
        return R_PRESS
    if s.ref == REF_PLAN and not tau <= s.t_end:
        return R_PLAN_END
    return -1


@_in_step
def _past(s):
    """How far [m] the reference has gone past the segment's end looking for its contact (the
    late-contact search, or the touch reflex going on past it); <= 0 if not past."""
    return s.ext_s if s.ref != REF_REFLEX else max(s.ext_s, s.reflex_s - s.s_total)


@_inlined
def _trace6(A):
    return A[0, 0] + A[1, 1] + A[2, 2] + A[3, 3] + A[4, 4] + A[5, 5]


@_in_step
def _turn(s, path):
    """The tool's orientation target at path position path [m] (SLERP from R0, Rodrigues' formula
    about rot_axis) into s.R_d, while the segment turns it."""
    angle = s.rot_rate * min(path, s.s_total)
    a, c, si = s.rot_axis, math.cos(angle), math.sin(angle)
    Rr = np.empty((3, 3))
    for r in range(3):
        for q in range(3):
            Rr[r, q] = (1.0 - c) * a[r] * a[q] + (c if r == q else 0.0)
    Rr[0, 1] -= si * a[2]
    Rr[1, 0] += si * a[2]
    Rr[0, 2] += si * a[1]
    Rr[2, 0] -= si * a[1]
    Rr[1, 2] -= si * a[0]
    Rr[2, 1] += si * a[0]
    _mm(s.R0, Rr, s.R_d)


@_in_step
def _reference(s, plan):
    """The step's target position, path speed and acceleration (s.p_ref, s.v, s.a_path) and, while
    the segment turns the tool, its orientation (s.R_d)."""
    plan_p, plan_s, plan_v, plan_a, search_v = plan
    s.planned = False
    if s.ref == REF_HOLD:
        _copy(s.p_ref, s.p_hold)
        s.v, s.a_path = 0.0, 0.0
        return
    if s.ref == REF_PLAN:  # the plan is sampled on the control grid: read the sample
        k = round((s.t - s.seg_start) / s.plan_dt)
        if k > s.plan_last:
            k = s.plan_last
        s.s, s.v, s.a_path, s.planned = plan_s[k], plan_v[k], plan_a[k], True
        _copy(s.p_ref, plan_p[k])
        if s.rot_rate != 0.0:
            _turn(s, s.s)
        return
    if s.ref == REF_REFLEX:  # on at the approach velocity
        s.v, s.a_path = s.v_approach, 0.0
        s.reflex_s += s.v * s.dt
        path = s.reflex_s
    else:  # REF_SEARCH past the plan's end: search_v's profile (Eq. 7) to the approach velocity
        k = round((s.t - s.ext_t0) / s.dt)
        v = search_v[k] if k < search_v.shape[0] else s.v_approach
        s.v, s.a_path = v, (v - s.ext_v) / s.dt
        s.ext_v = v
        s.ext_s += v * s.dt
        path = s.s_total + s.ext_s
        s.s = path
    for i in range(3):
        s.p_ref[i] = s.seg_p0[i] + s.seg_dir[i] * path
    if s.rot_rate != 0.0:
        _turn(s, path)


@_in_step
def _finish(s, T, rows, prev_v):
    """The end of a step after detection: the record's row; True if the step ends its segment."""
    record_row(rows, prev_v, s, T)
    s.steps += 1
    if s.press_t < math.inf and s.t >= s.contact_t:  # a new contact before its press: its force's direction
        for i in range(3):
            s.f_contact[i] += s.f_meas[i]
    tau = s.t - s.seg_start
    return ((s.advance == ADVANCE_CONTACT and s.t - s.contact_t >= s.stable)
            or (s.advance == ADVANCE_DURATION and tau >= s.duration)
            or (s.advance == ADVANCE_PLAN_END and tau >= s.t_end))


@_in_step
def _weights(s):
    """The blends' weights at s.t: alpha (Eq. 6) and the fading force axes' (a release's)."""
    s.alpha = ramp_value(s.a0, s.a1, s.t0, s.ramp, s.t)
    for a in range(3):
        if s.fade[a] != 0.0:
            s.force_axes[a] = ramp_value(1.0, 0.0, s.fade_t0[a], s.fade_T, s.t)


@_in_step
def _stretched(Lam, limit):
    """Whether Lambda's largest eigenvalue is over limit [kg] (its trace bounds the eigenvalues:
    they are computed only when the trace is over)."""
    return _trace6(Lam) > limit and np.linalg.eigvalsh(Lam)[-1] > limit


@njit(cache=True)
def run_steps(sim, st, law, terms, det, fm, plan, rec):
    """Up to st.max_steps steps of a trial (see the module's docstring); st.reason says why it
    stopped, st.steps how many steps it finished.

    sim: (functions, views): MuJoCo's C mj_step1, mj_step2, mj_jacSite, mj_jacDot, mj_solveM,
    the model's and data's addresses, the ee site and body ids; the data's qpos, qvel, ctrl,
    qfrc_bias, site_xpos, site_xmat, the F/T site's orientation and force, two (6, nv) scratch
    Jacobians (``sim.Simulator.compiled``). st: a ``STEP`` record array (1,); law: ``LAW`` (2,);
    terms: ``TERMS`` (1,); det: the detector's record array (1,); fm: the forward model's mode
    (W, P); plan: (positions (k, 3), s, v, a, the search's speeds); rec: (the record's rows, the
    last step's velocity, the F/T noise block)."""
    fns, views = sim
    step1, step2 = fns[0], fns[1]
    m, d = fns[5], fns[6]
    ctrl, ft_R, ft_f = views[2], views[6], views[7]
    s, T, D = st[0], terms[0], det[0]
    W, P = fm
    rows, prev_v, noise = rec
    s.steps, s.events, s.deferred = 0, 0, 0
    if s.pending:  # the step the last call stopped in: finish it
        s.pending = False
        if _finish(s, T, rows, prev_v):
            s.reason = R_SEGMENT_END
            return
    for _ in range(s.max_steps - s.steps):
        r = _before(s, views, noise, rows)
        if r >= 0:
            s.reason = r
            return
        _reference(s, plan)
        step1(m, d)
        ok = arm_terms(sim, st, T)
        if ok and _stretched(T.Lambda, s.max_inertia):
            s.reason, s.past = R_REACH, _past(s)  # the arm stretched towards a singular pose
            return
        turning = s.rot_rate if s.ref != REF_HOLD and s.s < s.s_total else 0.0  # [rad/m]
        for i in range(3):
            s.v_d[i] = s.seg_dir[i] * s.v
            s.a_d[i] = s.seg_dir[i] * s.a_path
            s.v_d[3 + i] = s.omega_dir[i] * turning * s.v
            s.a_d[3 + i] = s.omega_dir[i] * turning * s.a_path
            s.f_meas[i] = s.f_true[i] + (noise[s.noise_i, i] if s.use_noise else 0.0)
        if s.use_noise:
            s.noise_i += 1
        _weights(s)
        if ok:
            saturated = control(s, law, T, W, P)
        else:  # a non-finite state: zero torque (the fault check ends the trial next step)
            _fill(s.u, 0.0)
            saturated = False
        s.sat_steps = s.sat_steps + 1 if saturated else 0
        for i in range(N):
            ctrl[i] = s.u[i]
        step2(m, d)
        s.t += s.dt
        for i in range(3):  # the new reading (world frame): the record's, and the next step's
            s.f_true[i] = -(ft_R[i, 0] * ft_f[0] + ft_R[i, 1] * ft_f[1] + ft_R[i, 2] * ft_f[2])
        if s.detector:
            ev = detect_step(D, s, T)
            if ev & ~s.deferrable:
                s.events, s.pending, s.reason = ev, True, R_EVENTS
                return
            s.deferred |= ev
        if _finish(s, T, rows, prev_v):
            s.reason = R_SEGMENT_END
            return
    s.reason = R_MAX_STEPS
