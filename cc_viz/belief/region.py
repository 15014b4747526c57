"""A contact's Gaussian belief (``Belief``) and the region of anticipated contact (paper Eq. 5).

The region is the confidence ellipsoid C = {p : (p - mu)^T Sigma^-1 (p - mu) <= lambda},
lambda = chi2.ppf(confidence, 3): which samples of a path lie in it, where a path enters and
leaves it, and its ellipsoid for drawing. ``prediction`` (the Kalman filter that learns the
belief) re-exports all of this as the public face of the two.

Pure numpy/scipy (and :mod:`cc_viz.model.rotations` for the ellipsoid's quaternion); no simulator imports.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from scipy import linalg, special

from cc_viz.model import rotations
from cc_viz.util.checks import finite_array, finite_float, symmetric_pd

DIM = 3


def _readonly(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.flags.writeable = False
    return a


def _lam(lam: Any) -> float:
    return finite_float(lam, "lam", positive=True)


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
        mean = finite_array(self.mean, "mean", (DIM,))
        cov = symmetric_pd(finite_array(self.cov, "cov", (DIM, DIM)), "cov")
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
    # chi2.ppf(c, DIM) as scipy.stats computes it (the same number), without importing
    # scipy.stats: ~0.3 s of every process's start (the app, each sweep worker).
    return float(2.0 * special.gammaincinv(DIM / 2.0, c))


def _belief(belief: Any) -> Belief:
    if not isinstance(belief, Belief):
        raise ValueError(f"belief must be a Belief, got {type(belief).__name__}")
    return belief


def _points(points: Any) -> tuple[np.ndarray, bool]:
    p = finite_array(points, "points")
    if p.shape == (DIM,):
        return p[None, :], True
    if p.ndim != 2 or p.shape[1] != DIM:
        raise ValueError(f"points must have shape (3,) or (N, 3), got shape {p.shape}")
    return p, False


def mahalanobis_sq(points: Any, belief: Belief, extra_cov: Any = None) -> np.ndarray | float:
    """Squared Mahalanobis distance (p - mu)^T Sigma^-1 (p - mu), via a Cholesky solve.

    Args:
        points: (3,) or (N, 3) positions [m].
        belief: the contact belief.
        extra_cov: None, or (N, 3, 3) symmetric positive semi-definite covariances [m^2] added to
            Sigma point by point (what a point's own circumstances add, e.g. ``tool_turn``'s).

    Returns:
        A float for a single point, else an (N,) array (dimensionless).
    """
    b = _belief(belief)
    p, single = _points(points)
    d = p - b.mean
    if extra_cov is not None:
        extra = finite_array(extra_cov, "extra_cov", (len(p), DIM, DIM))
        d2 = np.einsum("ni,ni->n", d, np.linalg.solve(b.cov + extra, d[:, :, None])[:, :, 0])
    else:
        L = linalg.cholesky(b.cov, lower=True)
        z = linalg.solve_triangular(L, d.T, lower=True)  # (3, N)
        d2 = np.sum(z * z, axis=0)
    return float(d2[0]) if single else d2


def in_region(points: Any, belief: Belief, lam: float, extra_cov: Any = None) -> np.ndarray:
    """Whether points lie in C = {p : mahalanobis_sq(p) <= lam} (Eq. 5).

    Args:
        points: (3,) or (N, 3) positions [m].
        belief: the contact belief.
        lam: region scale (> 0), e.g. ``confidence_to_lambda(0.95)``.
        extra_cov: None, or (N, 3, 3) covariances added to the belief's point by point
            (:func:`mahalanobis_sq`).

    Returns:
        A bool array of shape () for one point or (N,).
    """
    lam = _lam(lam)
    return np.asarray(mahalanobis_sq(points, belief, extra_cov) <= lam)


class Crossing(NamedTuple):
    """Sample indices where a sampled path enters and leaves the anticipated region.

    Attributes:
        enter: first index >= start inside the region (the boundary p_c), or None if never.
        exit: first index after ``enter`` outside the region again, or None if the path ends
            inside (or never enters).
    """

    enter: int | None
    exit: int | None


def region_crossing(points: Any, belief: Belief, lam: float, start: int = 0, extra_cov: Any = None) -> Crossing:
    """First entry into and next exit from the anticipated region along a sampled path.

    Args:
        points: (N, 3) path samples [m], in path order.
        belief: the contact belief.
        lam: region scale (> 0).
        start: first sample index to consider, 0 <= start <= N.
        extra_cov: None, or (N, 3, 3) covariances added to the belief's sample by sample.

    Returns:
        A :class:`Crossing` of sample indices (into ``points``, not relative to ``start``).
    """
    p = finite_array(points, "points")
    if p.ndim != 2 or p.shape[1] != DIM:
        raise ValueError(f"points must have shape (N, 3), got shape {p.shape}")
    if isinstance(start, bool) or not isinstance(start, (int, np.integer)) or not 0 <= start <= len(p):
        raise ValueError(f"start must be an int in [0, {len(p)}], got {start!r}")
    start = int(start)
    if start == len(p):
        return Crossing(None, None)
    inside = in_region(p[start:], belief, lam, None if extra_cov is None else np.asarray(extra_cov)[start:])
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
        force_axes: (3,) bool, world axes under force control; or (3, 3) the projection S on the
            force-controlled directions (contact normals of any orientation).

    Returns:
        (N, 3) copy of the points with the force-controlled part replaced by belief.mean's.
    """
    p = np.array(finite_array(points, "points"), dtype=float)
    axes = np.asarray(force_axes)
    if axes.shape == (DIM, DIM):
        return p + (belief.mean - p) @ axes  # S symmetric: p - S (p - mean), row by row
    axes = axes.astype(bool)
    if axes.shape != (DIM,):
        raise ValueError(f"force_axes must have shape (3,) or (3, 3), got {axes.shape}")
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
