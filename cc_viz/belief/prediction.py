"""Contact-position belief (paper Eq. 1): the Kalman filter that learns it.

One :class:`ContactFilter` per expected contact holds a Gaussian belief about the contact position
in task space (world frame, metres). Each detected contact is a measurement (the end-effector
position from forward kinematics at the detection instant) that corrects the belief with the
Kalman equations of the paper:

    mu_k|k-1 = A mu + B u             Sigma_k|k-1 = A Sigma A^T + Q
    v = y - H mu_k|k-1                S = H Sigma_k|k-1 H^T + R
    K = Sigma_k|k-1 H^T S^-1          mu_k|k = mu_k|k-1 + K v      Sigma_k|k = Sigma_k|k-1 - K S K^T

The belief itself and the region of anticipated contact (Eq. 5) are :mod:`cc_viz.belief.region`'s.

Pure numpy/scipy; no simulator imports.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from scipy import linalg

from cc_viz.util.checks import finite_array, symmetric_pd, symmetric_psd
from cc_viz.belief.region import DIM, Belief

__all__ = ["DEFAULT_MEASUREMENT_STD_M", "ContactFilter"]

DEFAULT_MEASUREMENT_STD_M = 1e-3
"""Default per-axis measurement noise std [m]: R = (1 mm)^2 I when R is not given (task files'
``measurement_std_m`` defaults to this too)."""


class ContactFilter:
    """Kalman filter over one contact position (paper Eq. 1).

    The state is the contact position x (3,) [m]. Defaults model a stationary object seen
    directly: A = I, B = 0, H = I, Q = 0 and R = (1 mm)^2 I. All matrices may be general:
    B is (3, k) with control u (k,), H is (m, 3) with measurements y (m,), R is (m, m).

    Every method validates its inputs (and the resulting covariance) before touching the state,
    so a rejected ``predict``/``update`` raises ValueError and leaves the filter unchanged.

    Args:
        mean: (3,) initial contact position guess [m].
        std: (3,) initial per-axis standard deviation [m], all > 0 (gives a diagonal covariance).
        cov: (3, 3) initial covariance [m^2], symmetric positive definite. Give exactly one of
            ``std`` or ``cov``.
        A: (3, 3) state transition ("self-activation" of the object); default identity.
        B: (3, k) control matrix; default zeros (3, 3).
        H: (m, 3) measurement matrix; default identity.
        Q: (3, 3) process noise [m^2], symmetric positive semi-definite; default zeros.
        R: (m, m) measurement noise [m^2], symmetric positive definite; default
            ``DEFAULT_MEASUREMENT_STD_M**2 * I``.
    """

    def __init__(
        self,
        mean: Any,
        std: Any = None,
        cov: Any = None,
        *,
        A: Any = None,
        B: Any = None,
        H: Any = None,
        Q: Any = None,
        R: Any = None,
    ) -> None:
        mean = finite_array(mean, "mean", (DIM,))
        if (std is None) == (cov is None):
            raise ValueError(
                "give exactly one of std ((3,) per-axis standard deviation [m], > 0) "
                "or cov ((3, 3) symmetric positive-definite covariance [m^2])"
            )
        if std is not None:
            std = finite_array(std, "std", (DIM,))
            if np.any(std <= 0.0):
                raise ValueError(f"std must be > 0 on every axis, got {std.tolist()}")
            cov = np.diag(std**2)
        else:
            cov = symmetric_pd(finite_array(cov, "cov", (DIM, DIM)), "cov")

        A = np.eye(DIM) if A is None else finite_array(A, "A", (DIM, DIM))
        B = np.zeros((DIM, DIM)) if B is None else finite_array(B, "B")
        if B.ndim != 2 or B.shape[0] != DIM or B.shape[1] < 1:
            raise ValueError(f"B must have shape (3, k) with k >= 1, got shape {B.shape}")
        H = np.eye(DIM) if H is None else finite_array(H, "H")
        if H.ndim != 2 or H.shape[1] != DIM or H.shape[0] < 1:
            raise ValueError(f"H must have shape (m, 3) with m >= 1, got shape {H.shape}")
        m = H.shape[0]
        Q = np.zeros((DIM, DIM)) if Q is None else symmetric_psd(finite_array(Q, "Q", (DIM, DIM)), "Q")
        if R is None:
            R = DEFAULT_MEASUREMENT_STD_M**2 * np.eye(m)
        else:
            R = symmetric_pd(finite_array(R, "R", (m, m)), "R")

        self._mean, self._cov = mean, cov
        self._A, self._B, self._H, self._Q, self._R = A, B, H, Q, R
        self._n_updates = 0

    # ------------------------------------------------------------------ state access
    @property
    def belief(self) -> Belief:
        """The current belief (an immutable copy)."""
        return Belief(self._mean, self._cov)

    @property
    def n_updates(self) -> int:
        """Number of accepted measurement updates so far."""
        return self._n_updates

    @property
    def H(self) -> np.ndarray:
        """(m, 3) measurement matrix (copy)."""
        return self._H.copy()

    @property
    def R(self) -> np.ndarray:
        """(m, m) default measurement noise [m^2] (copy)."""
        return self._R.copy()

    # ------------------------------------------------------------------ Kalman steps
    def predict(self, u: Any = None) -> Belief:
        """Time update: mu <- A mu + B u, Sigma <- A Sigma A^T + Q.

        Args:
            u: (k,) control input matching B's columns; default zeros.

        Returns:
            The predicted belief (also stored).

        Raises:
            ValueError: bad ``u`` or a predicted covariance that is not positive definite
                (e.g. singular A with Q = 0); the state is then unchanged.
        """
        k = self._B.shape[1]
        u = np.zeros(k) if u is None else finite_array(u, "u", (k,))
        mean = self._A @ self._mean + self._B @ u
        cov = self._A @ self._cov @ self._A.T + self._Q
        cov = 0.5 * (cov + cov.T)
        _check_result(mean, cov, "predict")
        self._mean, self._cov = mean, cov
        return self.belief

    def update(self, y: Any, R: Any = None) -> Belief:
        """Measurement update with the paper's equations (innovation, S, K, mean, covariance).

        Args:
            y: (m,) measurement, e.g. the end-effector position at contact detection [m].
            R: optional (m, m) SPD measurement noise [m^2] for this measurement only
                (defaults to the filter's R).

        Returns:
            The corrected belief (also stored).

        Raises:
            ValueError: non-finite or wrongly shaped ``y``/``R``, non-SPD ``R``, or a corrected
                covariance that lost positive definiteness numerically; the state is unchanged.
        """
        m = self._H.shape[0]
        y = finite_array(y, "y", (m,))
        R = self._R if R is None else symmetric_pd(finite_array(R, "R", (m, m)), "R")
        H, P = self._H, self._cov
        v = y - H @ self._mean  # innovation
        S = H @ P @ H.T + R
        S = 0.5 * (S + S.T)
        try:
            S_chol = linalg.cho_factor(S, lower=True)
        except linalg.LinAlgError:
            raise ValueError("update: innovation covariance S = H Sigma H^T + R is not SPD") from None
        K = linalg.cho_solve(S_chol, H @ P).T  # P H^T S^-1 (P, S symmetric)
        mean = self._mean + K @ v
        cov = P - K @ S @ K.T
        cov = 0.5 * (cov + cov.T)
        _check_result(mean, cov, "update")
        self._mean, self._cov = mean, cov
        self._n_updates += 1
        return self.belief

    def widen(self, extra_cov: Any) -> Belief:
        """Sigma <- Sigma + extra_cov: admit the belief was too sure (a contact missed, or found
        far outside its region). extra_cov (3, 3) symmetric positive semi-definite [m^2]."""
        cov = self._cov + symmetric_psd(finite_array(extra_cov, "extra_cov", (DIM, DIM)), "extra_cov")
        cov = 0.5 * (cov + cov.T)
        _check_result(self._mean, cov, "widen")
        self._cov = cov
        return self.belief

    def scale(self, factors: Any) -> Belief:
        """Sigma <- D Sigma D, D = diag(factors): each axis' std times its factor (>= 1), the
        correlations kept. Positive definite by construction (a widening Sigma + (D Sigma D - Sigma)
        would not be: that difference is indefinite once the factors differ and Sigma has
        correlations)."""
        d = finite_array(factors, "factors", (DIM,))
        if np.any(d < 1.0):
            raise ValueError(f"factors must be >= 1 (a widening), got {d.tolist()}")
        cov = self._cov * np.outer(d, d)
        cov = 0.5 * (cov + cov.T)
        _check_result(self._mean, cov, "scale")
        self._cov = cov
        return self.belief

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict[str, Any]:
        """Full filter state as plain lists (JSON-serialisable; floats round-trip exactly)."""
        return {
            "mean": self._mean.tolist(),
            "cov": self._cov.tolist(),
            "A": self._A.tolist(),
            "B": self._B.tolist(),
            "H": self._H.tolist(),
            "Q": self._Q.tolist(),
            "R": self._R.tolist(),
            "n_updates": self._n_updates,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ContactFilter:
        """Inverse of :meth:`to_dict` (validates everything again)."""
        missing = {"mean", "cov"} - set(data)
        if missing:
            raise ValueError(f"data is missing keys {sorted(missing)}")
        f = cls(
            data["mean"],
            cov=data["cov"],
            A=data.get("A"),
            B=data.get("B"),
            H=data.get("H"),
            Q=data.get("Q"),
            R=data.get("R"),
        )
        n = data.get("n_updates", 0)
        if not isinstance(n, int) or isinstance(n, bool) or n < 0:
            raise ValueError(f"n_updates must be a non-negative int, got {n!r}")
        f._n_updates = n
        return f

    def copy(self) -> ContactFilter:
        """An independent copy."""
        return ContactFilter.from_dict(self.to_dict())

    def __repr__(self) -> str:
        return (
            f"ContactFilter(mean={np.round(self._mean, 6).tolist()}, "
            f"std={np.round(np.sqrt(np.diag(self._cov)), 6).tolist()}, n_updates={self._n_updates})"
        )


def _check_result(mean: np.ndarray, cov: np.ndarray, step: str) -> None:
    if not (np.all(np.isfinite(mean)) and np.all(np.isfinite(cov))):
        raise ValueError(f"{step}: result is not finite; state left unchanged")
    try:
        linalg.cholesky(cov, lower=True)
    except linalg.LinAlgError:
        raise ValueError(
            f"{step}: resulting covariance is not positive definite "
            f"(smallest eigenvalue {np.linalg.eigvalsh(cov).min():.3g}); state left unchanged"
        ) from None
