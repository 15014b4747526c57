"""Contact-position belief (paper Eq. 1) and the region of anticipated contact (Eq. 5).

One :class:`ContactFilter` per expected contact holds a Gaussian belief about the contact position
in task space (world frame, metres). Each detected contact is a measurement (the end-effector
position from forward kinematics at the detection instant) that corrects the belief with the
Kalman equations of the paper:

    mu_k|k-1 = A mu + B u             Sigma_k|k-1 = A Sigma A^T + Q
    v = y - H mu_k|k-1                S = H Sigma_k|k-1 H^T + R
    K = Sigma_k|k-1 H^T S^-1          mu_k|k = mu_k|k-1 + K v      Sigma_k|k = Sigma_k|k-1 - K S K^T

The region of anticipated contact is the confidence ellipsoid
C = {p : (p - mu)^T Sigma^-1 (p - mu) <= lambda}, lambda = chi2.ppf(confidence, 3).

Pure numpy/scipy (and :mod:`cc_viz.rotations` for the ellipsoid's quaternion); no simulator imports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import linalg, stats

from cc_viz import rotations
from cc_viz.checks import finite_float

__all__ = [
    "DEFAULT_MEASUREMENT_STD_M",
    "Belief",
    "ContactFilter",
    "Crossing",
    "Ellipsoid",
    "confidence_to_lambda",
    "ellipsoid",
    "in_region",
    "mahalanobis_sq",
    "region_crossing",
]

DIM = 3
DEFAULT_MEASUREMENT_STD_M = 1e-3
"""Default per-axis measurement noise std [m]: R = (1 mm)^2 I when R is not given (task files'
``measurement_std_m`` defaults to this too)."""


# --------------------------------------------------------------------------- validation helpers
def _array(x: Any, name: str, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """A finite float copy of ``x`` with the given shape, else ValueError naming ``name``."""
    try:
        a = np.array(x, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array, got {x!r}") from exc
    if shape is not None and a.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {a.tolist()}")
    return a


def _symmetric(m: np.ndarray, name: str) -> np.ndarray:
    scale = max(1.0, float(np.max(np.abs(m)))) if m.size else 1.0
    if not np.allclose(m, m.T, rtol=0.0, atol=1e-9 * scale):
        raise ValueError(f"{name} must be symmetric, got {m.tolist()}")
    return 0.5 * (m + m.T)


def _spd(m: np.ndarray, name: str) -> np.ndarray:
    """Symmetrised ``m`` if it is symmetric positive definite, else ValueError."""
    m = _symmetric(m, name)
    try:
        linalg.cholesky(m, lower=True)
    except linalg.LinAlgError:
        eig = np.linalg.eigvalsh(m)
        raise ValueError(
            f"{name} must be symmetric positive definite; smallest eigenvalue is {eig.min():.3g}"
        ) from None
    return m


def _psd(m: np.ndarray, name: str) -> np.ndarray:
    """Symmetrised ``m`` if it is symmetric positive semi-definite, else ValueError."""
    m = _symmetric(m, name)
    eig = np.linalg.eigvalsh(m)
    if eig.min() < -1e-12 * max(1.0, float(np.abs(eig).max())):
        raise ValueError(
            f"{name} must be symmetric positive semi-definite; smallest eigenvalue is {eig.min():.3g}"
        )
    return m


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _lam(lam: Any) -> float:
    return finite_float(lam, "lam", positive=True)


# --------------------------------------------------------------------------- belief and filter
@dataclass(frozen=True, eq=False)
class Belief:
    """Gaussian belief about a contact position (world frame).

    Attributes:
        mean: (3,) expected contact position [m].
        cov: (3, 3) symmetric positive-definite covariance [m^2].
    """

    mean: np.ndarray
    cov: np.ndarray

    def __post_init__(self) -> None:
        mean = _array(self.mean, "mean", (DIM,))
        cov = _spd(_array(self.cov, "cov", (DIM, DIM)), "cov")
        object.__setattr__(self, "mean", _readonly(mean))
        object.__setattr__(self, "cov", _readonly(cov))

    @property
    def std(self) -> np.ndarray:
        """(3,) per-axis standard deviation [m] (square root of the covariance diagonal)."""
        return np.sqrt(np.diag(self.cov))

    def to_dict(self) -> dict[str, list]:
        """Plain-list form for JSON: ``{"mean": [3], "cov": [[3]x3]}``."""
        return {"mean": self.mean.tolist(), "cov": self.cov.tolist()}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> Belief:
        """Inverse of :meth:`to_dict` (validates)."""
        return cls(mean=data["mean"], cov=data["cov"])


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
        mean = _array(mean, "mean", (DIM,))
        if (std is None) == (cov is None):
            raise ValueError(
                "give exactly one of std ((3,) per-axis standard deviation [m], > 0) "
                "or cov ((3, 3) symmetric positive-definite covariance [m^2])"
            )
        if std is not None:
            std = _array(std, "std", (DIM,))
            if np.any(std <= 0.0):
                raise ValueError(f"std must be > 0 on every axis, got {std.tolist()}")
            cov = np.diag(std**2)
        else:
            cov = _spd(_array(cov, "cov", (DIM, DIM)), "cov")

        A = np.eye(DIM) if A is None else _array(A, "A", (DIM, DIM))
        B = np.zeros((DIM, DIM)) if B is None else _array(B, "B")
        if B.ndim != 2 or B.shape[0] != DIM or B.shape[1] < 1:
            raise ValueError(f"B must have shape (3, k) with k >= 1, got shape {B.shape}")
        H = np.eye(DIM) if H is None else _array(H, "H")
        if H.ndim != 2 or H.shape[1] != DIM or H.shape[0] < 1:
            raise ValueError(f"H must have shape (m, 3) with m >= 1, got shape {H.shape}")
        m = H.shape[0]
        Q = np.zeros((DIM, DIM)) if Q is None else _psd(_array(Q, "Q", (DIM, DIM)), "Q")
        if R is None:
            R = DEFAULT_MEASUREMENT_STD_M**2 * np.eye(m)
        else:
            R = _spd(_array(R, "R", (m, m)), "R")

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
        u = np.zeros(k) if u is None else _array(u, "u", (k,))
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
        y = _array(y, "y", (m,))
        R = self._R if R is None else _spd(_array(R, "R", (m, m)), "R")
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
        cov = self._cov + _psd(_array(extra_cov, "extra_cov", (DIM, DIM)), "extra_cov")
        cov = 0.5 * (cov + cov.T)
        _check_result(self._mean, cov, "widen")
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


# --------------------------------------------------------------------------- anticipated region
def confidence_to_lambda(confidence: float) -> float:
    """Region scale lambda = chi-square percent point function of ``confidence`` (3 DOF).

    Args:
        confidence: probability mass inside the region, strictly in (0, 1), e.g. 0.95.

    Returns:
        lambda, a squared Mahalanobis distance (e.g. 7.8147 for 0.95).
    """
    try:
        c = float(confidence)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"confidence must be a number strictly in (0, 1), got {confidence!r}") from exc
    if not (0.0 < c < 1.0):  # also rejects NaN
        raise ValueError(f"confidence must be strictly in (0, 1), got {confidence!r}")
    return float(stats.chi2.ppf(c, DIM))


def _belief(belief: Any) -> Belief:
    if not isinstance(belief, Belief):
        raise ValueError(f"belief must be a Belief, got {type(belief).__name__}")
    return belief


def _points(points: Any) -> tuple[np.ndarray, bool]:
    p = _array(points, "points")
    if p.shape == (DIM,):
        return p[None, :], True
    if p.ndim != 2 or p.shape[1] != DIM:
        raise ValueError(f"points must have shape (3,) or (N, 3), got shape {p.shape}")
    return p, False


def mahalanobis_sq(points: Any, belief: Belief) -> np.ndarray | float:
    """Squared Mahalanobis distance (p - mu)^T Sigma^-1 (p - mu), via a Cholesky solve.

    Args:
        points: (3,) or (N, 3) positions [m].
        belief: the contact belief.

    Returns:
        A float for a single point, else an (N,) array (dimensionless).
    """
    b = _belief(belief)
    p, single = _points(points)
    L = linalg.cholesky(b.cov, lower=True)
    z = linalg.solve_triangular(L, (p - b.mean).T, lower=True)  # (3, N)
    d2 = np.sum(z * z, axis=0)
    return float(d2[0]) if single else d2


def in_region(points: Any, belief: Belief, lam: float) -> np.ndarray:
    """Whether points lie in C = {p : mahalanobis_sq(p) <= lam} (Eq. 5).

    Args:
        points: (3,) or (N, 3) positions [m].
        belief: the contact belief.
        lam: region scale (> 0), e.g. ``confidence_to_lambda(0.95)``.

    Returns:
        A bool array of shape () for one point or (N,).
    """
    lam = _lam(lam)
    return np.asarray(mahalanobis_sq(points, belief) <= lam)


class Crossing(NamedTuple):
    """Sample indices where a sampled path enters and leaves the anticipated region.

    Attributes:
        enter: first index >= start inside the region (the boundary p_c), or None if never.
        exit: first index after ``enter`` outside the region again, or None if the path ends
            inside (or never enters).
    """

    enter: int | None
    exit: int | None


def region_crossing(points: Any, belief: Belief, lam: float, start: int = 0) -> Crossing:
    """First entry into and next exit from the anticipated region along a sampled path.

    Args:
        points: (N, 3) path samples [m], in path order.
        belief: the contact belief.
        lam: region scale (> 0).
        start: first sample index to consider, 0 <= start <= N.

    Returns:
        A :class:`Crossing` of sample indices (into ``points``, not relative to ``start``).
    """
    p = _array(points, "points")
    if p.ndim != 2 or p.shape[1] != DIM:
        raise ValueError(f"points must have shape (N, 3), got shape {p.shape}")
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or not 0 <= start <= len(p):
        raise ValueError(f"start must be an int in [0, {len(p)}], got {start!r}")
    start = int(start)
    if start == len(p):
        return Crossing(None, None)
    inside = in_region(p[start:], belief, lam)
    hits = np.flatnonzero(inside)
    if hits.size == 0:
        return Crossing(None, None)
    enter = int(hits[0])
    outs = np.flatnonzero(~inside[enter:])
    exit_ = None if outs.size == 0 else start + enter + int(outs[0])
    return Crossing(start + enter, exit_)


def along_motion_axes(points: Any, belief: Belief, force_axes: Any) -> np.ndarray:
    """The path as the region test should see it: force-controlled coordinates set to the mean.

    Along a force-controlled axis the tool's position is set by the surface it presses on, not
    by P (pressing 5 N into the table puts the tip 2 mm below P). A belief learned from measured
    contacts sits there too; once it is tighter than that offset, P itself would miss the
    region. Only the motion axes can tell where along the path the contact is.

    Args:
        points: (N, 3) path samples [m].
        belief: the contact belief.
        force_axes: (3,) bool, world axes under force control.

    Returns:
        (N, 3) copy of the points with the force-controlled columns replaced by belief.mean.
    """
    p = np.array(_array(points, "points"), dtype=float)
    axes = np.asarray(force_axes, dtype=bool)
    if axes.shape != (DIM,):
        raise ValueError(f"force_axes must have shape (3,), got {axes.shape}")
    p[:, axes] = belief.mean[axes]
    return p


class Ellipsoid(NamedTuple):
    """The region's ellipsoid for drawing.

    Attributes:
        center: (3,) centre [m] (the belief mean).
        semi_axes: (3,) semi-axis lengths [m], sqrt(lam * eigenvalues), ascending.
        rotation: (3, 3) rotation matrix, det = +1, columns are the axis directions (world).
        quat_wxyz: (4,) the same rotation as a unit quaternion, wxyz order, w >= 0.
    """

    center: np.ndarray
    semi_axes: np.ndarray
    rotation: np.ndarray
    quat_wxyz: np.ndarray


def ellipsoid(belief: Belief, lam: float) -> Ellipsoid:
    """Centre, semi-axes and orientation of the region C = {p : mahalanobis_sq(p) <= lam}.

    A surface point is ``center + rotation @ (semi_axes * n)`` for any unit vector n.
    """
    b, lam = _belief(belief), _lam(lam)
    eigvals, vecs = np.linalg.eigh(b.cov)
    if np.linalg.det(vecs) < 0.0:
        vecs[:, -1] *= -1.0
    return Ellipsoid(
        center=b.mean.copy(),
        semi_axes=np.sqrt(lam * np.clip(eigvals, 0.0, None)),
        rotation=vecs,
        quat_wxyz=rotations.matrix_to_quat(vecs),
    )
