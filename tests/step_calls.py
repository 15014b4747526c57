"""Python entry points to the compiled step's functions, for the tests.

The package compiles the step's functions without a CPython wrapper (they are only ever called by
``kernels.run_steps``; see ``kernels._in_step``), so a test calls each through a jitted shim of the
same name and arguments. Not cached: numba's cache does not notice a change of a callee in another
file, so a cached shim would run an edited (or mutated) kernel's old code.
"""

from numba import njit

from cc_viz.control import kernels


@njit
def arm_terms(sim, st, T):
    return kernels.arm_terms(sim, st, T)


@njit
def task_space(T, qd, min_eig):
    return kernels.task_space(T, qd, min_eig)


@njit
def control(s, law, T, W, P):
    return kernels.control(s, law, T, W, P)


@njit
def law_torque(s, T, L, scale, u, k):
    return kernels.law_torque(s, T, L, scale, u, k)


@njit
def rls_step(W, P, forgetting, v, fn, f, learn, f_hat):
    return kernels.rls_step(W, P, forgetting, v, fn, f, learn, f_hat)


@njit
def detect_step(D, s, T):
    return kernels.detect_step(D, s, T)


@njit
def record_row(rows, prev_v, s, T):
    return kernels.record_row(rows, prev_v, s, T)


@njit
def clip(u, lo, hi, out):
    return kernels.clip(u, lo, hi, out)


@njit
def log3(R, out):
    return kernels.log3(R, out)


@njit
def median(x):
    return kernels._median(x)
