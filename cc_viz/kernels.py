"""Compiled (numba) kernels for the 1 kHz control step: arm dynamics, the control law, the RLS update.

Why: at these sizes (7 joints, 6x6 task space) numpy and Pinocchio's Python bindings cost ~1 us per
call in overhead alone, and a control step made ~100 such calls. Here each of ``arm_terms``,
``osc_torque`` and ``rls_step`` is one call of plain loops over preallocated arrays, and a
trial's step makes three compiled calls: the control law (``control_step``), contact detection
(``detect_step``, ``detection.Detector``'s numbers) and the record's row (``record_row``).
``plain_steps`` (at the end) runs most of a trial's steps, those calls and the physics, in one.
Detection and the record call ``np.dot`` where the Python code they replaced used numpy's
``dot`` (BLAS, the same bits). The control law's small products are loops (a BLAS call costs
~0.2 us at these sizes): its torques differ from numpy's in the last bits (tests hold them to
the reference within 1e-9 Nm), and a whole run's summary by up to ~1e-8 relative. Tests hold
each kernel to a Python reference.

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
from numba import carray, njit, types  # noqa: E402
from numba.core import cgutils  # noqa: E402
from numba.extending import intrinsic  # noqa: E402


# ---------------------------------------------------------------------- small spatial helpers
@njit(cache=True, inline="always")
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
def _inertia_apply(m, h, Ibar, x, out):
    """out = I x for the spatial inertia (m, h = m c, Ibar) at the origin: (m v - h x w, h x v + Ibar w)."""
    out[0] = m * x[0] - (h[1] * x[5] - h[2] * x[4])
    out[1] = m * x[1] - (h[2] * x[3] - h[0] * x[5])
    out[2] = m * x[2] - (h[0] * x[4] - h[1] * x[3])
    for r in range(3):
        out[3 + r] = Ibar[r, 0] * x[3] + Ibar[r, 1] * x[4] + Ibar[r, 2] * x[5]
    out[3] += h[1] * x[2] - h[2] * x[1]
    out[4] += h[2] * x[0] - h[0] * x[2]
    out[5] += h[0] * x[1] - h[1] * x[0]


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
def _inverse_from_upper(U, Ainv, Ui):
    """A^-1 = U^-1 U^-T (exactly symmetric) for A = U^T U; Ui: (n, n) workspace."""
    n = U.shape[0]
    Ui[:, :] = 0.0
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
# Small products as loops: numba's ``@`` calls BLAS, ~1 us each at these sizes. These three and
# _cross are inlined (inline="always"): a call cost more than their work (together ~1.5 us of
# arm_terms' ~6). Inlining the other spatial helpers too gained nothing measurable and cost
# compile time.
@njit(cache=True, inline="always")
def _mv(A, x, out):
    """out = A x."""
    for i in range(A.shape[0]):
        s = 0.0
        for j in range(A.shape[1]):
            s += A[i, j] * x[j]
        out[i] = s


@njit(cache=True, inline="always")
def _mm(A, B, out):
    """out = A B."""
    for i in range(A.shape[0]):
        for j in range(B.shape[1]):
            s = 0.0
            for k in range(A.shape[1]):
                s += A[i, k] * B[k, j]
            out[i, j] = s


@njit(cache=True, inline="always")
def _dot(a, b):
    s = 0.0
    for i in range(a.shape[0]):
        s += a[i] * b[i]
    return s


# Flat buffers: a compiled call costs ~65 ns per array argument to unbox, so arm_terms and
# osc_torque take the chain parameters and the dynamics terms as one array each and carve views.
# Each array starts at a multiple of 8 doubles (64 bytes), as aligned as a separately allocated
# one: BLAS kernels (the ``@`` in osc_torque) may take alignment-dependent paths. _padded is
# compiled so that the kernels sizing their temporaries use the rule _carve and _views use.
@njit(cache=True, inline="always")
def _padded(size):
    """The doubles an array of ``size`` takes in a flat buffer (a multiple of 8)."""
    return (size + 7) // 8 * 8


# The three buffers' layouts: the shapes the compiled _chain, _terms and _law carve, in order.
def _chain_shapes(n):
    return ((n, 3, 3), (n, 3), (n, 3), (n,), (n, 3), (n, 3, 3), (3, 3), (3,), (3,))


def _terms_shapes(n):
    return ((3,), (3, 3), (6, n), (6, n), (n, n), (n, n), (n, n), (n,), (n,), (6, 6), (n, 6), (6, 6), (6,), (6,))


def _law_shapes(n):
    return ((3, 3), (3,), (3,), (3,), (3,), (3, 3), (13 + 2 * n,), (13 + 2 * n,), (n,), (n,), (3,), (3,), (6,),
            (6,), (6,), (3,), (n,), (n,))


def _length(shapes):
    return sum(_padded(math.prod(s)) for s in shapes)


def _views(buf, shapes):
    """numpy views of buf in the layout ``_carve`` makes (each at a multiple of 8 doubles), made
    in Python: asking the compiled carving for them would load it from numba's cache (~0.1 s
    each, in every process)."""
    if buf.shape[0] != _length(shapes):
        raise ValueError(f"flat buffer of {buf.shape[0]} doubles, the layout needs {_length(shapes)}")
    out, at = [], 0
    for shape in shapes:
        size = math.prod(shape)
        out.append(buf[at:at + size].reshape(shape))
        at += _padded(size)
    return tuple(out)


def chain_length(n):
    """Length of the flat buffer ``chain_views`` carves (n joints)."""
    return _length(_chain_shapes(n))


def terms_length(n):
    """Length of the flat buffer ``terms_views`` carves (n joints)."""
    return _length(_terms_shapes(n))


@intrinsic
def _pointer(typingctx, address):
    """The integer address as a raw pointer (numba's documented recipe for ``carray``)."""
    def codegen(context, builder, signature, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)
    return types.voidptr(address), codegen


@njit(cache=True)
def _carve(buf, at, shape):
    """The array of the given shape at buf[at:], and the offset of the next one: a bare ``carray``
    on buf's memory, valid only while buf is (inside one kernel call; ``_views`` makes views for
    Python). No reshape, no reference count: a few ns where reshape's view costs ~20, and the
    kernels carve ~60 arrays a step. Not inlined: ~60 inlined copies double the compile time."""
    size = 1
    for d in shape:
        size *= d
    nxt = at + _padded(size)
    if nxt > buf.shape[0]:  # a carray would write past the end
        raise IndexError("flat buffer too short")
    return carray(_pointer(buf.ctypes.data + 8 * at), shape, np.float64), nxt


@njit(cache=True)
def _chain(buf, n):
    jR, at = _carve(buf, 0, (n, 3, 3))
    jp, at = _carve(buf, at, (n, 3))
    axis, at = _carve(buf, at, (n, 3))
    mass, at = _carve(buf, at, (n,))
    com, at = _carve(buf, at, (n, 3))
    inertia, at = _carve(buf, at, (n, 3, 3))
    eeR, at = _carve(buf, at, (3, 3))
    eep, at = _carve(buf, at, (3,))
    gravity, at = _carve(buf, at, (3,))
    if at != buf.shape[0]:
        raise ValueError("chain buffer: wrong length (see chain_length)")
    return jR, jp, axis, mass, com, inertia, eeR, eep, gravity


def chain_views(buf, n):
    """The chain parameters of ``arm_terms`` (jR, jp, axis, mass, com, inertia, eeR, eep,
    gravity; see there) as views of one flat buffer of ``chain_length(n)``."""
    return _views(buf, _chain_shapes(n))


@njit(cache=True)
def _terms(buf, n):
    p, at = _carve(buf, 0, (3,))
    R, at = _carve(buf, at, (3, 3))
    J, at = _carve(buf, at, (6, n))
    Jdot, at = _carve(buf, at, (6, n))
    M, at = _carve(buf, at, (n, n))
    Minv, at = _carve(buf, at, (n, n))
    C, at = _carve(buf, at, (n, n))
    g, at = _carve(buf, at, (n,))
    h, at = _carve(buf, at, (n,))
    Lambda, at = _carve(buf, at, (6, 6))
    Jbar, at = _carve(buf, at, (n, 6))
    Gamma, at = _carve(buf, at, (6, 6))
    eta, at = _carve(buf, at, (6,))
    xd, at = _carve(buf, at, (6,))
    if at != buf.shape[0]:
        raise ValueError("terms buffer: wrong length (see terms_length)")
    return p, R, J, Jdot, M, Minv, C, g, h, Lambda, Jbar, Gamma, eta, xd


def terms_views(buf, n):
    """The arrays of ``dynamics.Terms`` in field order (p, R, J, Jdot, M, Minv, C, g, h, Lambda,
    Jbar, Gamma, eta, xd) as views of one flat buffer of ``terms_length(n)``."""
    return _views(buf, _terms_shapes(n))


@njit(cache=True)
def arm_terms(chain, min_eig, q, qd, terms):
    """Every term of ``dynamics.Terms`` at (q, qd), written into the flat buffer ``terms`` (the
    layout of ``terms_views``); chain: the model's parameters in the layout of ``chain_views``.
    Returns False if M is not positive definite (non-finite q); then every term but p, R, J and
    Jdot is NaN, which the control law turns into zero torque."""
    n = q.shape[0]
    p, R, J, Jdot, M, Minv, C, g, h, Lambda, Jbar, Gamma, eta, xd = _terms(terms, n)
    if _arm_terms(*_chain(chain, n), min_eig, q, qd, p, R, J, Jdot, M, Minv, C, g, h, Lambda, Jbar, Gamma, eta, xd):
        return True
    for a in (M.ravel(), Minv.ravel(), C.ravel(), g, h, Lambda.ravel(), Jbar.ravel(), Gamma.ravel(), eta, xd):
        a[:] = np.nan
    return False


@njit(cache=True)
def _arm_terms(jR, jp, axis, mass, com, inertia, eeR, eep, gravity, min_eig, q, qd,
               p, R, J, Jdot, M, Minv, C, g, h, Lambda, Jbar, Gamma, eta, xd):
    """Every term of ``dynamics.Terms`` at (q, qd), written into the given arrays.

    Model (n joints, a serial chain; joint i's parent is joint i - 1, joint 0's the world):
        jR (n, 3, 3), jp (n, 3): joint placements in the parent joint's frame; axis (n, 3): the
        joint's unit rotation axis in its own frame; mass (n,), com (n, 3), inertia (n, 3, 3): the
        body of each joint (centre and inertia about it in the joint's frame); eeR (3, 3), eep (3,):
        end-effector frame in the last joint's frame; gravity (3,) [m/s^2]; min_eig: cut-off of
        the eigenvalues of J M^-1 J^T (see ``ArmDynamics``).
    Outputs as named in ``Terms``. Returns False if M is not positive definite (non-finite q).
    """
    n = q.shape[0]
    # Every temporary of the step is carved from one allocation (~35 separate ones cost ~20 ns
    # each): first this function's, then each helper's own from ``tmp`` (reused helper to helper:
    # each writes its temporaries before reading them). The length bounds what the carves take;
    # _carve checks it.
    work = np.empty(2 * n * n + 61 * n + 243)
    Rw, at = _carve(work, 0, (3, 3))   # the last joint's frame, world axes
    pw, at = _carve(work, at, (3,))    # and its origin [m]
    v, at = _carve(work, at, (6,))     # the last body's velocity
    S, at = _carve(work, at, (n, 6))   # world motion axes at the origin
    Sd, at = _carve(work, at, (n, 6))  # their time derivatives v_k x S_k
    V, at = _carve(work, at, (n, 6))   # body velocities
    # Spatial inertias at the origin in 10 numbers: mass, h = m c (3,), Ibar = Ic - m [c]x [c]x
    # (3, 3); I (v, w) = (m v - h x w, h x v + Ibar w). Bodies' own, then composites (subtrees).
    ms, at = _carve(work, at, (n,))
    hs, at = _carve(work, at, (n, 3))
    Ib, at = _carve(work, at, (n, 3, 3))
    Hb, at = _carve(work, at, (n, 6))
    G, at = _carve(work, at, (n, 6))
    tmp = work[at:]
    Rw[:, :] = 0.0
    for r in range(3):
        Rw[r, r] = 1.0
    pw[:] = 0.0
    v[:] = 0.0
    Hb[:, :] = 0.0
    G[:, :] = 0.0
    _forward_pass(jR, jp, axis, mass, com, inertia, q, qd, Rw, pw, v, S, Sd, V, ms, hs, Ib, tmp)
    _body_coriolis(ms, hs, Ib, S, V, Hb, G, tmp)
    _joint_space(ms, hs, Ib, S, Sd, Hb, G, gravity, M, C, g, tmp)
    _end_effector(Rw, pw, v, S, Sd, eeR, eep, p, R, J, Jdot, tmp)
    _mv(C, qd, h)
    h += g
    _mv(J, qd, xd)
    return _task_space(M, Minv, J, C, g, Jdot, min_eig, Lambda, Jbar, Gamma, eta, tmp)


@njit(cache=True, inline="always")  # one compiled function with arm_terms: no call overhead
def _rodrigues(a, qi, Rj):
    """Rj = rotation by qi about the unit axis a: I cos q + sin q [a]x + (1 - cos q) a a^T."""
    cq, sq = math.cos(qi), math.sin(qi)
    for r in range(3):
        for s_ in range(3):
            Rj[r, s_] = (1.0 - cq) * a[r] * a[s_] + (cq if r == s_ else 0.0)
    Rj[0, 1] -= sq * a[2]
    Rj[1, 0] += sq * a[2]
    Rj[0, 2] += sq * a[1]
    Rj[2, 0] -= sq * a[1]
    Rj[1, 2] -= sq * a[0]
    Rj[2, 1] += sq * a[0]


@njit(cache=True, inline="always")
def _forward_pass(jR, jp, axis, mass, com, inertia, q, qd, Rw, pw, v, S, Sd, V, ms, hs, Ib, tmp):
    """Joint frames down the chain (Rw, pw end at the last joint's), motion axes S and their
    derivatives Sd, body velocities V (v ends as the last one's) and the bodies' own inertias."""
    Rp, at = _carve(tmp, 0, (3, 3))
    Rj, at = _carve(tmp, at, (3, 3))
    T33, at = _carve(tmp, at, (3, 3))
    z, at = _carve(tmp, at, (3,))
    t3, at = _carve(tmp, at, (3,))
    c, at = _carve(tmp, at, (3,))
    for i in range(q.shape[0]):
        # oMi = oM_parent * placement * rot(axis, q_i)
        _mv(Rw, jp[i], t3)
        pw += t3
        _mm(Rw, jR[i], Rp)
        a = axis[i]
        _rodrigues(a, q[i], Rj)
        _mm(Rp, Rj, Rw)
        _mv(Rp, a, z)
        _cross(pw, z, t3)  # a rotation about z through pw, seen at the origin: v = pw x z
        for r in range(3):
            S[i, r] = t3[r]
            S[i, 3 + r] = z[r]
        for r in range(6):
            v[r] += S[i, r] * qd[i]
            V[i, r] = v[r]
        _motion_cross(v, S[i], Sd[i])
        _mv(Rw, com[i], c)
        c += pw
        m = mass[i]
        ms[i] = m
        _mm(Rw, inertia[i], T33)
        for r in range(3):
            hs[i, r] = m * c[r]
            for s_ in range(3):  # Rw I Rw^T - m [c]x [c]x = Rw I Rw^T + m (|c|^2 1 - c c^T)
                Ib[i, r, s_] = (T33[r, 0] * Rw[s_, 0] + T33[r, 1] * Rw[s_, 1] + T33[r, 2] * Rw[s_, 2]
                                + m * ((c[0] * c[0] + c[1] * c[1] + c[2] * c[2] if r == s_ else 0.0) - c[r] * c[s_]))


@njit(cache=True, inline="always")
def _body_coriolis(ms, hs, Ib, S, V, Hb, G, tmp):
    """Body Coriolis terms B_i(v_i) w = 1/2 (v x* I w - I (v x w) + w x* I v) and B_i^T w (the last
    term's sign flipped), summed over the subtree: Hb_k = sum_{i>=k} B_i S_k, G_k = sum B_i^T S_k."""
    IS, at = _carve(tmp, 0, (6,))
    vS, at = _carve(tmp, at, (6,))
    IvS, at = _carve(tmp, at, (6,))
    Iv, at = _carve(tmp, at, (6,))
    c1, at = _carve(tmp, at, (6,))
    c2, at = _carve(tmp, at, (6,))
    for i in range(ms.shape[0]):
        _inertia_apply(ms[i], hs[i], Ib[i], V[i], Iv)
        for k in range(i + 1):
            _inertia_apply(ms[i], hs[i], Ib[i], S[k], IS)
            _motion_cross(V[i], S[k], vS)
            _inertia_apply(ms[i], hs[i], Ib[i], vS, IvS)
            _force_cross(V[i], IS, c1)
            _force_cross(S[k], Iv, c2)
            for r in range(6):
                common = c1[r] - IvS[r]
                Hb[k, r] += 0.5 * (common + c2[r])
                G[k, r] += 0.5 * (common - c2[r])


@njit(cache=True, inline="always")
def _joint_space(ms, hs, Ib, S, Sd, Hb, G, gravity, M, C, g, tmp):
    """The bodies' inertias made composite (in place), then M, C and g."""
    n = ms.shape[0]
    for i in range(n - 2, -1, -1):  # composite inertias
        ms[i] += ms[i + 1]
        hs[i] += hs[i + 1]
        Ib[i] += Ib[i + 1]
    a0, at = _carve(tmp, 0, (6,))
    a0[:] = 0.0
    for r in range(3):
        a0[r] = -gravity[r]
    F, at = _carve(tmp, at, (6,))
    c1, at = _carve(tmp, at, (6,))
    for j in range(n):  # Ic symmetric: S_j^T Ic_j x = (Ic_j S_j) . x
        _inertia_apply(ms[j], hs[j], Ib[j], S[j], F)
        g[j] = _dot(F, a0)
        for k in range(j + 1):
            M[j, k] = M[k, j] = _dot(F, S[k])
            C[j, k] = _dot(F, Sd[k]) + _dot(G[j], S[k])  # j >= k
        _inertia_apply(ms[j], hs[j], Ib[j], Sd[j], c1)
        for r in range(6):
            c1[r] += Hb[j, r]
        for i in range(j):
            C[i, j] = _dot(S[i], c1)  # i < j


@njit(cache=True, inline="always")
def _end_effector(Rw, pw, v, S, Sd, eeR, eep, p, R, J, Jdot, tmp):
    """End-effector: pose, LOCAL_WORLD_ALIGNED Jacobian and its time derivative."""
    t3, at = _carve(tmp, 0, (3,))
    z, at = _carve(tmp, at, (3,))
    pe_dot, at = _carve(tmp, at, (3,))
    _mv(Rw, eep, t3)
    for r in range(3):
        p[r] = pw[r] + t3[r]
    _mm(Rw, eeR, R)
    _cross(v[3:], p, t3)
    for r in range(3):
        pe_dot[r] = v[r] + t3[r]
    for k in range(S.shape[0]):
        _cross(S[k, 3:], p, t3)
        for r in range(3):
            J[r, k] = S[k, r] + t3[r]
            J[3 + r, k] = S[k, 3 + r]
        _cross(Sd[k, 3:], p, t3)
        _cross(S[k, 3:], pe_dot, z)
        for r in range(3):
            Jdot[r, k] = Sd[k, r] + t3[r] + z[r]
            Jdot[3 + r, k] = Sd[k, 3 + r]


@njit(cache=True, inline="always")
def _task_space(M, Minv, J, C, g, Jdot, min_eig, Lambda, Jbar, Gamma, eta, tmp):
    """M^-1 by Cholesky, Lambda = (J M^-1 J^T)^-1 with the eigenvalue cut-off, Jbar, Gamma, eta.
    False if M is not positive definite."""
    n = M.shape[0]
    U, at = _carve(tmp, 0, (n, n))
    Ui, at = _carve(tmp, at, (n, n))
    MinvJt, at = _carve(tmp, at, (n, 6))
    A, at = _carve(tmp, at, (6, 6))
    U6, at = _carve(tmp, at, (6, 6))
    U6i, at = _carve(tmp, at, (6, 6))
    T6, at = _carve(tmp, at, (6, n))
    L6, at = _carve(tmp, at, (6, n))
    if not _cholesky_upper(M, U):
        return False
    _inverse_from_upper(U, Minv, Ui)
    for r in range(n):
        for s_ in range(6):
            MinvJt[r, s_] = _dot(Minv[r], J[s_])
    _mm(J, MinvJt, A)
    ok = _cholesky_upper(A, U6)
    if ok:
        _inverse_from_upper(U6, Lambda, U6i)
        ok = Lambda[0, 0] + Lambda[1, 1] + Lambda[2, 2] + Lambda[3, 3] + Lambda[4, 4] + Lambda[5, 5] \
            <= (1.0 / min_eig if min_eig > 0 else np.inf)
    if not ok:  # near a singularity (or not positive definite): cut the eigenvalues off
        w, Vv = np.linalg.eigh(0.5 * (A + A.T))
        X = Vv / np.sqrt(np.maximum(w, min_eig))
        Lambda[:, :] = X @ X.T
    _mm(MinvJt, Lambda, Jbar)
    _mm(Jbar.T, C, T6)  # a transposed view: the same loops, no copy
    _mm(Lambda, Jdot, L6)
    T6 -= L6
    _mm(T6, Jbar, Gamma)
    _mv(Jbar.T, g, eta)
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
def osc_torque(terms, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame, f_ext, h_ff,
               params, stiffness_scale, dt, posture, force_integral, u):
    """``TaskSpaceController.compute`` (see there for the law and the arguments); writes u (7,)
    and updates force_integral (3,) in place. terms: the flat buffer of ``terms_views``; params:
    the controller's constants, see ``control_params``."""
    p, R, J, _, _, _, _, _, _, Lambda, Jbar, Gamma, eta, xd = _terms(terms, q.shape[0])
    _law_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame,
                f_ext, h_ff, params, stiffness_scale, dt, posture, force_integral, u)


def control_params(stiffness, damping_ratio, gains, posture_k, posture_d, tau_low, tau_high):
    """``osc_torque``'s params: (6,) stiffness, zeta, gains (kp, ki, damping, integral limit),
    posture stiffness and damping, (n,) torque limits low and high, as one flat array."""
    return np.concatenate([stiffness, [damping_ratio], gains, [posture_k, posture_d], tau_low, tau_high]).astype(float)


@njit(cache=True)
def _osc_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd,
                p_d, R_d, v_d, a_d, force_axes, force_n, frame, f_ext, k, k_scale, zeta, h_ff,
                gains, dt, posture, posture_k, posture_d, force_integral, tau_low, tau_high, u):
    """The law of ``osc_torque`` on separate arrays: stiffness k (6,), its translation scaled by
    k_scale; gains = (kp, ki, damping [N s/m], integral limit [N])."""
    n = q.shape[0]
    # The temporaries carved from one allocation, as in _arm_terms; elementwise loops do each
    # array expression's arithmetic in its order (the same numbers).
    work = np.empty(11 * _padded(6) + 2 * _padded(9) + 2 * _padded(n))  # 11 arrays of <= 6, two 3x3, two of n
    w, at = _carve(work, 0, (6,))
    dx, at = _carve(work, at, (6,))
    E, at = _carve(work, at, (3, 3))
    hc, at = _carve(work, at, (6,))
    la, at = _carve(work, at, (6,))
    gv, at = _carve(work, at, (6,))
    Sm, at = _carve(work, at, (3, 3))
    Pa, at = _carve(work, at, (6,))
    Pv, at = _carve(work, at, (6,))
    t3, at = _carve(work, at, (3,))
    err, at = _carve(work, at, (3,))
    fi, at = _carve(work, at, (3,))
    y, at = _carve(work, at, (6,))
    tau0, at = _carve(work, at, (n,))
    tau, at = _carve(work, at, (n,))
    for i in range(3):
        dx[i] = p_d[i] - p[i]
    _mm(R_d, R.T, E)  # loops, not BLAS (~1 us a law at these sizes)
    log3(E, dx[3:])
    for i in range(6):
        stiff = k[i] * k_scale if i < 3 and k_scale != 1.0 else k[i]
        kd = 2.0 * zeta * math.sqrt(stiff * max(Lambda[i, i], 1e-6))
        w[i] = stiff * dx[i] + kd * (v_d[i] - xd[i]) + h_ff[i]
    nf = 0
    for i in range(3):
        nf += force_axes[i]
    if nf == 0:
        force_integral[:] = 0.0
        _mv(Lambda, a_d, la)
        _mv(Gamma, v_d, gv)
        for i in range(6):
            hc[i] = la[i] + gv[i] + eta[i] + w[i]
    else:
        for i in range(3):  # F diag(axes) F^T: projection on the force-controlled axes
            for j in range(3):
                s = 0.0
                for a in range(3):
                    if force_axes[a]:
                        s += frame[i, a] * frame[j, a]
                Sm[i, j] = s
        Pa[:] = a_d  # motion-subspace targets
        Pv[:] = v_d
        _mv(Sm, a_d[:3], t3)
        for i in range(3):
            Pa[i] -= t3[i]
        _mv(Sm, v_d[:3], t3)
        for i in range(3):
            Pv[i] -= t3[i]
        _mv(Lambda, Pa, la)
        _mv(Gamma, Pv, gv)
        for i in range(6):
            hc[i] = la[i] + gv[i] + eta[i] + w[i]
        kp, ki, damp, lim = gains[0], gains[1], gains[2], gains[3]
        for i in range(3):
            t3[i] = force_n[i] + f_ext[i]
        _mv(Sm, t3, err)
        c = ki * dt
        for i in range(3):  # np.minimum / np.maximum: NaN stays NaN
            fi[i] = np.minimum(np.maximum(force_integral[i] + c * err[i], -lim), lim)
        _mv(Sm, fi, force_integral)
        for i in range(3):
            fi[i] = force_n[i] - damp * xd[i] - w[i]
        _mv(Sm, fi, t3)
        for i in range(3):
            hc[i] += t3[i] + kp * err[i] + force_integral[i]
    for i in range(n):
        tau0[i] = posture_k * (posture[i] - q[i]) - posture_d * qd[i]
    _mv(Jbar.T, tau0, y)
    for i in range(6):
        y[i] = hc[i] - y[i]
    _mv(J.T, y, tau)
    for i in range(n):
        tau[i] += tau0[i]
    clip(tau, tau_low, tau_high, u)


@njit(cache=True)
def clip(tau, low, high, out):
    """out = tau clipped to [low, high]; non-finite entries become zero (fail safe)."""
    for i in range(tau.shape[0]):
        x = tau[i]
        out[i] = 0.0 if not math.isfinite(x) else min(max(x, low[i]), high[i])


# ---------------------------------------------------------------------- one whole control step
def law_length(n):
    """Length of the flat buffer ``law_views`` carves (n joints)."""
    return _length(_law_shapes(n))


@njit(cache=True)
def _law(buf, n):
    R_d, at = _carve(buf, 0, (3, 3))        # target orientation (the segment's)
    direction, at = _carve(buf, at, (3,))   # the segment's unit direction: v_d = direction v_path
    force_axes, at = _carve(buf, at, (3,))  # 1.0 on force-controlled world axes
    force_n, at = _carve(buf, at, (3,))     # force to apply along them [N]
    motion_axes, at = _carve(buf, at, (3,))  # 1.0 on the others
    frame, at = _carve(buf, at, (3, 3))
    params1, at = _carve(buf, at, (13 + 2 * n,))  # the default law's (control_params)
    params2, at = _carve(buf, at, (13 + 2 * n,))  # the transition law's
    posture1, at = _carve(buf, at, (n,))
    posture2, at = _carve(buf, at, (n,))
    integral1, at = _carve(buf, at, (3,))   # their force integrals (state)
    integral2, at = _carve(buf, at, (3,))
    v_d, at = _carve(buf, at, (6,))         # outputs: the reference twist and acceleration,
    a_d, at = _carve(buf, at, (6,))
    h_ff, at = _carve(buf, at, (6,))        # the feed-forward wrench,
    f_hat, at = _carve(buf, at, (3,))       # the forward model's prediction (zero if none),
    u2, at = _carve(buf, at, (n,))          # scratch: the transition law's torques
    saturated, at = _carve(buf, at, (n,))   # |u| at or above these [Nm] counts as saturated
    if at != buf.shape[0]:
        raise ValueError("law buffer: wrong length (see law_length)")
    return (R_d, direction, force_axes, force_n, motion_axes, frame, params1, params2, posture1, posture2,
            integral1, integral2, v_d, a_d, h_ff, f_hat, u2, saturated)


def law_views(buf, n):
    """The arrays ``control_step`` reads and writes besides its arguments, in the order of
    ``_law`` (R_d, direction, force_axes, force_n, motion_axes, frame, params1, params2, posture1,
    posture2, integral1, integral2, v_d, a_d, h_ff, f_hat, u2, saturated), as views of one flat
    buffer of ``law_length(n)``."""
    return _views(buf, _law_shapes(n))


@njit(cache=True)
def control_step(chain, min_eig, q, qd, terms, law, p_d, v_path, a_path, f_meas, alpha, dt,
                 W, P, forgetting, adapt, use_fm, learn, trusted, in_contact, u):
    """One control step's numbers in one call (``controller.BlendedLaw.step``): the arm's terms
    at (q, qd) into ``terms`` (``arm_terms``); the forward model's step (``fm_step``, if use_fm)
    on the measured force f_meas, its prediction cancelled along the motion axes while in
    contact (h_ff) and its stiffness scale on the default law; the default law (``osc_torque``,
    if alpha < 1) and the transition law (if alpha > 0) towards p_d, moving along the segment
    at v_path [m/s] and a_path [m/s^2]; blended (Eq. 6) and clipped into u. Everything else in
    the layout of ``law_views``. Returns True if a torque is saturated."""
    n = q.shape[0]
    (R_d, direction, force_axes, force_n, motion_axes, frame, params1, params2, posture1, posture2,
     integral1, integral2, v_d, a_d, h_ff, f_hat, u2, sat) = _law(law, n)
    arm_terms(chain, min_eig, q, qd, terms)  # NaN terms for a non-finite state: zero torque below
    p, R, J, _, _, _, _, _, _, Lambda, Jbar, Gamma, eta, xd = _terms(terms, n)
    for i in range(3):
        v_d[i] = direction[i] * v_path
        a_d[i] = direction[i] * a_path
    scale = 1.0
    if use_fm:
        normal = 0.0  # |force| summed over the force axes
        for i in range(3):
            if force_axes[i] != 0.0:
                normal += abs(f_meas[i])
        fm_step(W, P, forgetting, adapt, trusted, xd[:3], normal, f_meas, learn, dt, f_hat)
        scale = adapt[1]
        for i in range(3):
            h_ff[i] = -f_hat[i] if (in_contact and motion_axes[i] != 0.0) else (-0.0 if in_contact else 0.0)
    else:
        f_hat[:] = 0.0
        h_ff[:3] = 0.0
    if alpha < 1.0:
        _law_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame,
                    f_meas, h_ff, params1, scale, dt, posture1, integral1, u)
    if alpha > 0.0:
        _law_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame,
                    f_meas, h_ff, params2, 1.0, dt, posture2, integral2, u2)
        if alpha == 1.0:
            u[:] = u2
        else:
            a = min(max(alpha, 0.0), 1.0)
            for i in range(n):
                u[i] = (1.0 - a) * u[i] + a * u2[i]
            clip(u, params1[13:13 + n], params1[13 + n:13 + 2 * n], u)
    saturated = False
    for i in range(n):
        if abs(u[i]) >= sat[i]:
            saturated = True
    return saturated


@njit(cache=True)
def _law_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame,
                f_ext, h_ff, params, stiffness_scale, dt, posture, force_integral, u):
    """``osc_torque`` on carved terms and one controller's params."""
    n = q.shape[0]
    _osc_torque(p, R, J, Lambda, Gamma, eta, Jbar, xd, q, qd, p_d, R_d, v_d, a_d, force_axes, force_n, frame,
                f_ext, params[:6], stiffness_scale, params[6], h_ff, params[7:11], dt, posture, params[11], params[12],
                force_integral, params[13:13 + n], params[13 + n:13 + 2 * n], u)


# ---------------------------------------------------------------------- contact detection
# ``detection.Detector``'s state, one flat array (indices below): the filter's numbers, flags
# (1.0 / 0.0), the settings it reads, its window lengths, the direction of the segment and two
# ring buffers. The lengths are data, not globals: numba's cache keeps a global's value from
# compile time and would not see an edit of detection's constants (another file).
D_F_FILT, D_F_BASE, D_P, D_P0, D_HAS_P0, D_TOUCH_P, D_ABOVE, D_F_K, D_V_K, D_TOUCHED, D_CONTACT, D_CAND = range(12)
D_PEAK, D_IMPACT, D_TOUCH_T, D_TOUCH_V, D_HELD, D_BLOCKED, D_V_ALONG = range(12, 19)
D_K_FILT, D_K_BASE, D_TOUCH_LEVEL, D_THRESHOLD, D_HIGH, D_SLIDE, D_CONFIRM, D_DEBOUNCE, D_WINDOW, D_DT, \
    D_TRAVEL = range(19, 30)
D_N_MEDIAN, D_N_IMPACT, D_N_LOOKBACK = range(30, 33)  # detection's MEDIAN_N, IMPACT_MEDIAN_N, TOUCH_LOOKBACK
D_DIR = 33   # (3,) the segment's unit direction
D_RAW = 36   # (n_impact,) the last raw forces along the motion [N], then (n_lookback,) speeds [m/s]
# What a step did that the Detector must act on (bits of detect_step's result).
EV_TOUCH, EV_UNTOUCH, EV_PEAK, EV_IMPACT, EV_CANDIDATE, EV_REJECT, EV_CLEAR = 1, 2, 4, 8, 16, 32, 64


def detect_state(n_median: int, n_impact: int, n_lookback: int) -> np.ndarray:
    """A zeroed state for ``detect_step`` with these window lengths."""
    S = np.zeros(D_RAW + n_impact + n_lookback)
    S[D_N_MEDIAN], S[D_N_IMPACT], S[D_N_LOOKBACK] = n_median, n_impact, n_lookback
    return S


def detect_speeds(S: np.ndarray) -> np.ndarray:
    """The ring of the last n_lookback speeds along the motion in a ``detect_state`` (a view)."""
    v0 = D_RAW + int(S[D_N_IMPACT])
    return S[v0:v0 + int(S[D_N_LOOKBACK])]


@njit(cache=True, inline="always")
def _median(a):
    """a[len(a) // 2] once a is sorted in place (ascending, NaN last, as numpy sorts); an insertion
    sort: for these few samples ~10x faster than np.sort, and the same element at every index."""
    for i in range(1, a.shape[0]):
        x = a[i]
        j = i - 1
        while j >= 0 and (x < a[j] or (a[j] != a[j] and x == x)):
            a[j + 1] = a[j]
            j -= 1
        a[j + 1] = x
    return a[a.shape[0] // 2]


@njit(cache=True, inline="always")
def _median_of(a, work):
    """The median (``_median``) of a, sorted in work (a unchanged)."""
    work[:] = a
    return _median(work)


@njit(cache=True)
def detect_step(S, f_before, f_meas, f_hat, xd, p, t, v_path, in_contact, free):
    """One step of ``detection.Detector`` (its ``_measure`` and ``_detect``, the same arithmetic in
    the same order), and the trial's forces for it: the force tested is f_meas - f_hat while in
    contact (else f_meas); f_before (the correction before this contact, (3,), the trial's) is
    updated while ``free`` (no contact made in the segment) and nothing touched; the impact is
    measured on f_meas + f_before. Numbers a Python step needs are left in S (touch time, speed,
    impact, peak, held time, whether blocked, the speed along the motion); returns the EV_ bits
    of the events the Detector completes in Python (noise draws, the gate, the logs)."""
    events = 0
    n_med, n_imp, n_look = int(S[D_N_MEDIAN]), int(S[D_N_IMPACT]), int(S[D_N_LOOKBACK])
    work = np.empty(2 * _padded(3) + _padded(n_med) + _padded(n_imp))  # the temporaries, one allocation
    fc, at = _carve(work, 0, (3,))
    ft, at = _carve(work, at, (3,))
    last, at = _carve(work, at, (n_med,))
    ordered, at = _carve(work, at, (n_imp,))
    for i in range(3):
        fc[i] = f_meas[i] - f_hat[i] if in_contact else f_meas[i]
    if free and S[D_TOUCHED] == 0.0:
        for i in range(3):
            f_before[i] = fc[i] - f_meas[i]
    d = S[D_DIR:D_DIR + 3]
    v0 = D_RAW + n_imp
    v_along = np.dot(xd[:3], d)  # BLAS, as numpy's dot: the same bits
    S[D_V_ALONG] = v_along
    p_along = np.dot(p, d)
    for i in range(3):
        ft[i] = f_meas[i] + f_before[i]
    S[D_P] = p_along
    if S[D_HAS_P0] == 0.0:
        S[D_P0], S[D_HAS_P0] = p_along, 1.0
    # _measure
    raw = S[D_RAW:v0]
    k = int(S[D_F_K]) % n_imp
    raw[k] = -np.dot(ft, d)
    S[D_F_K] += 1.0
    for j in range(n_med):
        last[j] = raw[(k - n_med + 1 + j) % n_imp]
    along = _median(last)
    S[D_F_FILT] += (along - S[D_F_FILT]) * S[D_K_FILT]
    rise = S[D_F_FILT] - S[D_F_BASE]
    if S[D_CONTACT] == 0.0:
        if S[D_TOUCHED] == 0.0:
            S[v0 + int(S[D_V_K]) % n_look] = v_along
            S[D_V_K] += 1.0
            if rise > S[D_TOUCH_LEVEL]:
                S[D_TOUCH_T], S[D_TOUCH_V] = t, np.max(S[v0:v0 + n_look])
                S[D_IMPACT] = _median_of(raw, ordered) - S[D_F_BASE]
                S[D_TOUCHED], S[D_TOUCH_P] = 1.0, S[D_P]
                events |= EV_TOUCH
            elif in_contact and v_along >= 0.5 * v_path:
                S[D_F_BASE] += (S[D_F_FILT] - S[D_F_BASE]) * S[D_K_BASE]
        elif math.isnan(S[D_ABOVE]) and S[D_P] - S[D_TOUCH_P] > S[D_TRAVEL]:
            S[D_TOUCHED] = 0.0
            b = S[D_F_BASE] + rise
            S[D_F_BASE] = b if b < S[D_F_FILT] else S[D_F_FILT]  # Python's min(f_filt, b)
            S[D_TOUCH_T] = S[D_TOUCH_V] = S[D_IMPACT] = np.nan
            events |= EV_UNTOUCH
    if rise > S[D_PEAK]:
        S[D_PEAK] = rise
        events |= EV_PEAK
    if S[D_TOUCHED] != 0.0 and t <= S[D_TOUCH_T] + S[D_WINDOW] + n_imp // 2 * S[D_DT]:
        r = _median_of(raw, ordered) - S[D_F_BASE]
        if r > S[D_IMPACT]:  # Python's max(impact, r)
            S[D_IMPACT] = r
        events |= EV_IMPACT
    if S[D_CONTACT] != 0.0:
        return events
    # _detect
    along = -np.dot(fc, d)
    stopped = not in_contact or (v_path > 1e-3 and v_along < 0.5 * v_path)
    blocked = along > S[D_HIGH] * S[D_THRESHOLD]
    at_start = in_contact and S[D_HAS_P0] != 0.0 and S[D_P] - S[D_P0] < S[D_SLIDE]
    if at_start and not blocked:
        S[D_ABOVE] = np.nan
        return events
    if along > S[D_THRESHOLD] and stopped:
        if math.isnan(S[D_ABOVE]):
            S[D_ABOVE] = t
        held = t - S[D_ABOVE]
        if held >= (S[D_CONFIRM] if at_start else S[D_DEBOUNCE]):
            S[D_HELD], S[D_BLOCKED] = held, 1.0 if blocked else 0.0
            events |= EV_CANDIDATE
        return events
    if not math.isnan(S[D_ABOVE]) and t - S[D_ABOVE] >= S[D_DEBOUNCE]:
        events |= EV_REJECT
    S[D_ABOVE] = np.nan
    if S[D_CAND] != 0.0:
        S[D_CAND] = 0.0
        events |= EV_CLEAR
    return events


# ---------------------------------------------------------------------- the trial's joint check
@njit(cache=True)
def joint_fault(q, qd, max_speed2):
    """A trial's check of the joint state every step: 1 if an angle or speed is not finite, 2 if
    |qd|^2 > max_speed2, else 0; and |qd|^2."""
    qq, speed2 = 0.0, 0.0
    for i in range(q.shape[0]):
        qq += q[i] * q[i]
        speed2 += qd[i] * qd[i]
    if not (math.isfinite(qq) and math.isfinite(speed2)):
        return 1, speed2
    return (2 if speed2 > max_speed2 else 0), speed2


# ---------------------------------------------------------------------- the record
@njit(cache=True)
def record_row(rows, k, p_cmd, p, v_plan, xd, prev_v, sensor_force, alpha, phase, q, dt):
    """Row k of ``records.Recorder``'s per-step columns (FIELDS' order without the known ones:
    p_cmd 3, p 3, v_cmd, v_plan, v, a, force 3, alpha, phase, q 7): v = |xd[:3]|, a = |xd[:3] -
    prev_v| / dt (0 in the first row), force = -sensor_force; prev_v becomes xd[:3]."""
    row = rows[k]
    row[0:3] = p_cmd
    row[3:6] = p
    row[6] = row[7] = v_plan
    v = xd[:3]
    row[8] = math.sqrt(np.dot(v, v))  # BLAS, as numpy's dot: the same bits
    if k:
        for i in range(3):  # prev_v becomes v - prev_v: no temporary
            prev_v[i] = v[i] - prev_v[i]
        row[9] = math.sqrt(np.dot(prev_v, prev_v)) / dt
    else:
        row[9] = 0.0
    for i in range(3):
        row[10 + i] = -sensor_force[i]
    row[13] = alpha
    row[14] = phase
    row[15:15 + q.shape[0]] = q
    prev_v[:] = v


# ---------------------------------------------------------------------- forward model
@njit(cache=True)
def rls_step(W, P, forgetting, velocity, normal_force_n, f_measured, learn, f_hat):
    """Features, prediction and (if learn) one RLS step of ``forward_model.WrenchModel``, in place.

    Writes the prediction before the update into f_hat (3,); returns |f_measured - f_hat| [N].
    """
    n = W.shape[1]
    work = np.empty(_padded(3) + 3 * _padded(n) + _padded(n * n))  # the temporaries, one allocation
    phi, at = _carve(work, 0, (n,))
    err, at = _carve(work, at, (3,))
    Pphi, at = _carve(work, at, (n,))
    gain, at = _carve(work, at, (n,))
    A, at = _carve(work, at, (n, n))
    speed = math.sqrt(velocity[0] ** 2 + velocity[1] ** 2 + velocity[2] ** 2)
    fn, sp = abs(normal_force_n), max(speed, 1e-3)
    for i in range(3):
        phi[i] = fn * (velocity[i] / sp)
        phi[3 + i] = velocity[i]
    phi[6] = 1.0
    for r in range(3):
        s = 0.0
        for j in range(n):
            s += W[r, j] * phi[j]
        f_hat[r] = s
        err[r] = f_measured[r] - s
    if learn:
        np.dot(P, phi, Pphi)  # BLAS, as P @ phi
        denominator = forgetting + phi @ Pphi
        for j in range(n):
            gain[j] = Pphi[j] / denominator
        for r in range(3):
            for j in range(n):
                W[r, j] += err[r] * gain[j]
        for i in range(n):
            for j in range(n):
                A[i, j] = (P[i, j] - gain[i] * Pphi[j]) / forgetting
        for i in range(n):
            for j in range(n):
                P[i, j] = 0.5 * (A[i, j] + A[j, i])
    return math.sqrt(err[0] ** 2 + err[1] ** 2 + err[2] ** 2)


@njit(cache=True)
def fm_step(W, P, forgetting, adapt, trusted, velocity, normal_force_n, f_measured, learn, dt, f_hat):
    """``ForwardModel.step``'s arithmetic: ``rls_step``, then the filtered prediction error and
    the stiffness scale it sets. adapt = [filtered error [N], stiffness scale, time constant [s],
    error low [N], error high [N], max scale], the first two updated in place; f_hat: the
    prediction before the update, zero unless the mode is trusted (enough updates)."""
    err = rls_step(W, P, forgetting, velocity, normal_force_n, f_measured, learn, f_hat)
    a = min(dt / adapt[2], 1.0)
    adapt[0] += a * (err - adapt[0])
    ramp = min(max((adapt[0] - adapt[3]) / (adapt[4] - adapt[3]), 0.0), 1.0)
    target = 1.0 + (adapt[5] - 1.0) * ramp
    adapt[1] += a * (target - adapt[1])
    if not trusted:
        f_hat[:] = 0.0


# ---------------------------------------------------------------------- a trial's plain steps
# ``trial.Trial.advance``'s loop: most steps of a trial change nothing but numbers (the plan's
# sample read, the law computed, the physics stepped, the detector fed, the row recorded).
# Trial.step does them in Python around the calls above, ~20 us a step of interpreter time, more
# than the physics; plain_steps runs them in one call, stepping MuJoCo through its C mj_step
# (``sim.Simulator.compiled``), with the same calls in the same order and the rest the same float
# operations as Trial.step's Python: the record is the same to the bit (tests run trials both
# ways). It is here, not in a module of its own, because numba's cache of a function is
# invalidated by edits of its own file only: in another file it would keep running the old
# control_step after an edit of this one. It stops at anything else:
# - before a step that Python must do whole (a window of the plan or the press is due, the plan
#   runs out, the timeout, a fault, the F/T noise block or the record's rows are used up):
#   nothing of that step is done (PLAIN_BEFORE);
# - in a step whose detector reports an event other than PI_DEFERRABLE's, or that ends its
#   segment: the step is done up to there, its values in the scratch arrays, and Trial
#   completes it (PLAIN_MID).
# The state it reads and writes: two arrays in the layouts of the PI_ and PF_ indices.
# Ints (int64 array): in, or in/out where marked.
(PI_MAX_STEPS, PI_SAT_STEPS, PI_NOISE_I, PI_REC_K, PI_N_UPDATES, PI_MIN_UPDATES, PI_USE_FM, PI_IN_CONTACT,
 PI_DETECTOR, PI_FREE, PI_HOLD, PI_LAST, PI_ADVANCE, PI_USE_NOISE, PI_QI, PI_VI, PI_PHASE_DEFAULT, PI_PHASE_BLENDING,
 PI_PHASE_TRANSITION, PI_PHASE_CONTACT, PI_STEPS, PI_CODE, PI_EV, PI_PLANNED, PI_DEFERRABLE, PI_DEFERRED) = range(26)
PI_LENGTH = 26
# PI_SAT_STEPS (saturated steps in a row), PI_NOISE_I (the next noise row), PI_REC_K (the next record
# row), PI_N_UPDATES (the forward model's mode's updates): in/out. PI_STEPS (steps done whole),
# PI_CODE, PI_EV (the detector's events in a MID step), PI_PLANNED (a step read the plan), PI_DEFERRED
# (the events of PI_DEFERRABLE's bits the loop went on through, or-ed: Python completes them after): out.
# PI_ADVANCE: when a step ends its segment (ADVANCE_ below).
ADVANCE_NONE, ADVANCE_CONTACT, ADVANCE_DURATION, ADVANCE_PLAN_END = 0, 1, 2, 3
PLAIN_BEFORE, PLAIN_MID = 0, 1

# Floats (float64 array).
(PF_T, PF_DT, PF_SEG_START, PF_TIMEOUT, PF_WINDOW, PF_PRESS, PF_T_END, PF_PLAN_DT, PF_A0, PF_A1, PF_T0, PF_RAMP,
 PF_CONTACT_T, PF_STABLE, PF_DURATION, PF_TRANSITION, PF_S, PF_MAX_SAT, PF_MAX_SPEED2, PF_MIN_EIG, PF_FORGETTING,
 PF_V, PF_ALPHA) = range(23)
PF_LENGTH = 23
# PF_T (time), PF_TRANSITION (time spent in transition), PF_S (the plan's path position): in/out;
# PF_V, PF_ALPHA: out, the last step's path speed and alpha. PF_WINDOW, PF_PRESS: when the next window
# of the plan starts (segment time) and the press is due (trial time), inf if none.


@njit(cache=True, inline="always")
def _ft_world(ft_R, ft_f, f_neg, out):
    """``sensor_force_world``: out = ft_R (-ft_f), by BLAS as numpy's ``dot`` (the same bits)."""
    for i in range(3):
        f_neg[i] = -ft_f[i]
    np.dot(ft_R, f_neg, out)


@njit(cache=True)
def plain_steps(mj_step, model, data, qpos, qvel, ctrl, ft_R, ft_f, noise, ints, fl, chain, terms, law, W, P,
                adapt, u, plan_p, plan_s, plan_v, plan_a, p_hold, S, f_before, rows, prev_v, q, qd, p_ref, f_meas):
    """Up to ints[PI_MAX_STEPS] plain steps of a trial (see above); q, qd, p_ref, f_meas:
    (7,), (7,), (3,), (3,) scratch, which after a MID stop hold that step's values."""
    n = q.shape[0]
    p, _, _, _, _, _, _, _, _, _, _, _, _, xd = _terms(terms, n)
    f_hat = _law(law, n)[15]
    f_true, f_neg = np.empty(3), np.empty(3)
    _ft_world(ft_R, ft_f, f_neg, f_true)  # this state's noise-free F/T force (Simulator.true_force)
    t, dt, seg_start, timeout = fl[PF_T], fl[PF_DT], fl[PF_SEG_START], fl[PF_TIMEOUT]
    t_window, t_press, t_end, plan_dt = fl[PF_WINDOW], fl[PF_PRESS], fl[PF_T_END], fl[PF_PLAN_DT]
    a0, a1, t0, ramp_T = fl[PF_A0], fl[PF_A1], fl[PF_T0], fl[PF_RAMP]
    contact_t, stable, duration, max_sat, max_speed2 = (fl[PF_CONTACT_T], fl[PF_STABLE], fl[PF_DURATION],
                                                         fl[PF_MAX_SAT], fl[PF_MAX_SPEED2])
    in_transition, s_path, min_eig, forgetting = fl[PF_TRANSITION], fl[PF_S], fl[PF_MIN_EIG], fl[PF_FORGETTING]
    sat_steps, noise_i, rec_k, n_updates = ints[PI_SAT_STEPS], ints[PI_NOISE_I], ints[PI_REC_K], ints[PI_N_UPDATES]
    min_updates, use_fm, in_contact = ints[PI_MIN_UPDATES], ints[PI_USE_FM] != 0, ints[PI_IN_CONTACT] != 0
    detector, free, hold, last = ints[PI_DETECTOR] != 0, ints[PI_FREE] != 0, ints[PI_HOLD] != 0, ints[PI_LAST]
    advance, use_noise, qi, vi = ints[PI_ADVANCE], ints[PI_USE_NOISE] != 0, ints[PI_QI], ints[PI_VI]
    code, ev, steps, planned, deferred, deferrable = PLAIN_BEFORE, 0, 0, 0, 0, ints[PI_DEFERRABLE]
    v_path, alpha, s_k = 0.0, 0.0, s_path
    for _ in range(ints[PI_MAX_STEPS]):
        # --- what ends the run before the step (Trial.step's checks, in its order)
        if rec_k >= rows.shape[0] or t > timeout:
            break
        for i in range(n):
            q[i] = qpos[qi + i]
            qd[i] = qvel[vi + i]
        bad, _ = joint_fault(q, qd, max_speed2)
        if bad or sat_steps * dt >= max_sat:
            break
        tau = t - seg_start
        if t_window <= tau + 1e-12 or t >= t_press:
            break
        # --- the reference (Trial._reference)
        if hold:
            a_path = 0.0
            v = 0.0
            for i in range(3):
                p_ref[i] = p_hold[i]
        else:
            if not tau <= t_end:
                break
            k = round(tau / plan_dt)
            if k > last:
                k = last
            s_k, v, a_path = plan_s[k], plan_v[k], plan_a[k]
            for i in range(3):
                p_ref[i] = plan_p[k, i]
        if use_noise and noise_i >= noise.shape[0]:
            break
        # --- the step: nothing above changed the trial
        if not hold:
            s_path = s_k
            planned = 1
        v_path = v
        if use_noise:
            for i in range(3):
                f_meas[i] = f_true[i] + noise[noise_i, i]
            noise_i += 1
        else:
            f_meas[:] = f_true
        uu = 1.0  # Activation.value
        if ramp_T > 0:
            uu = (t - t0) / ramp_T
            uu = 0.0 if uu < 0.0 else (1.0 if uu > 1.0 else uu)
        alpha = a0 + (a1 - a0) * uu
        learn = use_fm and free and alpha == 0.0  # ForwardModel.begin_step
        if learn:
            n_updates += 1
        trusted = use_fm and n_updates >= min_updates
        saturated = control_step(chain, min_eig, q, qd, terms, law, p_ref, v_path, a_path, f_meas, alpha, dt, W, P,
                                 forgetting, adapt, use_fm, learn, trusted, in_contact, u)
        sat_steps = sat_steps + 1 if saturated else 0
        for i in range(n):
            ctrl[i] = u[i]
        mj_step(model, data)
        t += dt
        _ft_world(ft_R, ft_f, f_neg, f_true)  # the new state's: the record's, and the next step's reading
        # --- detection; the segment's end (Trial._detect, _advance_segment)
        if detector:
            ev = detect_step(S, f_before, f_meas, f_hat, xd, p, t, v_path, in_contact, free)
            if ev & ~deferrable:
                code = PLAIN_MID
                break
            deferred |= ev
            ev = 0
        tau = t - seg_start
        if ((advance == ADVANCE_CONTACT and t - contact_t >= stable) or (advance == ADVANCE_DURATION and tau >= duration)
                or (advance == ADVANCE_PLAN_END and tau >= t_end)):
            code = PLAIN_MID
            break
        # --- the record (Trial._record)
        if not free:
            phase = ints[PI_PHASE_CONTACT]
        elif alpha >= 1.0:
            phase = ints[PI_PHASE_TRANSITION]
        elif alpha > 0.0:
            phase = ints[PI_PHASE_BLENDING]
        else:
            phase = ints[PI_PHASE_DEFAULT]
        if alpha > 0.0:
            in_transition += dt
        record_row(rows, rec_k, p_ref, p, v_path, xd, prev_v, f_true, alpha, phase, q, dt)
        rec_k += 1
        steps += 1
    fl[PF_T], fl[PF_TRANSITION], fl[PF_S], fl[PF_V], fl[PF_ALPHA] = t, in_transition, s_path, v_path, alpha
    ints[PI_SAT_STEPS], ints[PI_NOISE_I], ints[PI_REC_K], ints[PI_N_UPDATES] = sat_steps, noise_i, rec_k, n_updates
    ints[PI_STEPS], ints[PI_CODE], ints[PI_EV], ints[PI_PLANNED], ints[PI_DEFERRED] = steps, code, ev, planned, deferred
    return steps
