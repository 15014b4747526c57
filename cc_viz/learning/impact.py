"""Impact-force learning: the approach-velocity update rule (paper Eq. 4) and a force-velocity fit.

After each detected contact the approach velocity is revised by
delta v_a = beta (F_d - F_m) [m/s], F_d the target and F_m the measured impact force along the
motion [N]. Every (approach velocity, impact force) pair is kept per contact; once the velocities
tried span MIN_FIT_SPAN_MPS and the least-squares line F = a v + b has a positive slope,
the approach velocity for a target force comes from inverting it (the paper's Table 1). Learning
uses the line only when it is trusted (:meth:`ImpactModel.trusted_fit`: the longest recent run of
pairs that fits it well).

With a linear plant F = a v + b the update rule gives the velocity error
e_{k+1} = (1 - beta a) e_k: monotone convergence for 0 < beta <= 1/a, oscillating convergence for
1/a < beta < 2/a, divergence for beta > 2/a. (The paper phrases the bound as "beta at most the
slope"; dimensionally it is beta <= 1/a, in (m/s)/N.)

Pure numpy; no simulator imports.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from cc_viz.util.checks import finite_float as _num

__all__ = ["DISTINCT_VELOCITY_TOL", "ImpactFit", "ImpactModel", "update_velocity"]

MIN_FIT_SPAN_MPS = 0.01
"""The fit sets the approach velocity only once the tried velocities span this much [m/s]."""

TRUST_WINDOW = 8
"""A trusted fit uses only the most recent this many pairs."""
TRUST_MIN_POINTS = 3
"""A fit is trusted only with at least this many pairs."""
TRUST_SLOPE = (20.0, 2000.0)
"""Physically plausible impact-force slopes [N/(m/s)] (a stiff tool on a table is ~150)."""
TRUST_RMS_N = 1.0
"""Residual RMS a trusted fit may have at least [N] (the filtered sensor noise is ~0.2 N)."""
TRUST_SLOPE_SE = 0.25
"""A trusted fit's slope has a standard error of at most this fraction of it."""
TRUST_NOISE_N = 0.3
"""Impact-force scatter assumed at least [N] when judging the slope's standard error."""

DISTINCT_VELOCITY_TOL = 1e-6
"""Two approach velocities closer than this [m/s] count as the same velocity for the fit."""


def _range(v_min: Any, v_max: Any) -> tuple[float, float]:
    lo, hi = _num(v_min, "v_min", nonneg=True), _num(v_max, "v_max", nonneg=True)
    if lo > hi:
        raise ValueError(f"v_min must be <= v_max, got v_min={v_min!r}, v_max={v_max!r}")
    return lo, hi


def update_velocity(
    v: float, f_target: float, f_measured: float, beta: float, v_min: float, v_max: float
) -> float:
    """The approach-velocity update of Eq. 4, clipped to the allowed range.

    Args:
        v: current approach velocity [m/s].
        f_target: desired impact force F_d along the motion [N].
        f_measured: measured impact force F_m along the motion [N].
        beta: learning rate [(m/s)/N], >= 0 (converges monotonically for beta <= 1/slope).
        v_min: lowest allowed approach velocity [m/s], >= 0.
        v_max: highest allowed approach velocity [m/s], >= v_min.

    Returns:
        clip(v + beta (F_d - F_m), v_min, v_max) [m/s].
    """
    v = _num(v, "v")
    f_target, f_measured = _num(f_target, "f_target"), _num(f_measured, "f_measured")
    beta = _num(beta, "beta", nonneg=True)
    lo, hi = _range(v_min, v_max)
    return float(min(max(v + beta * (f_target - f_measured), lo), hi))


class ImpactFit(NamedTuple):
    """Least-squares line F = slope * v + intercept.

    Attributes:
        slope: [N/(m/s)].
        intercept: [N].
        r2: coefficient of determination (1 for a perfect fit; 1 also when all forces are equal
            and fitted exactly).
        n: number of (velocity, force) pairs used.
    """

    slope: float
    intercept: float
    r2: float
    n: int

    def force_at(self, v: float) -> float:
        """Predicted impact force [N] at approach velocity v [m/s]."""
        return self.slope * float(v) + self.intercept


def _line(v: np.ndarray, f: np.ndarray) -> ImpactFit | None:
    """Least-squares line F = slope v + intercept through the pairs, or None with fewer than 2
    distinct velocities."""
    if len(v) < 2 or np.ptp(v) <= DISTINCT_VELOCITY_TOL:
        return None
    X = np.column_stack([v, np.ones_like(v)])
    (slope, intercept), *_ = np.linalg.lstsq(X, f, rcond=None)
    resid = f - (slope * v + intercept)
    ss_res, ss_tot = float(resid @ resid), float(np.sum((f - f.mean()) ** 2))
    r2 = 1.0 - ss_res / ss_tot if ss_tot > 0.0 else (1.0 if ss_res <= 1e-24 else 0.0)
    return ImpactFit(float(slope), float(intercept), float(r2), len(v))


class ImpactModel:
    """History of (approach velocity [m/s], impact force [N]) pairs for one contact."""

    def __init__(self) -> None:
        self._v: list[float] = []
        self._f: list[float] = []

    def add(self, v: float, f: float) -> None:
        """Record one contact: approach velocity v [m/s] (> 0) and measured impact force f [N]."""
        v, f = _num(v, "v", positive=True), _num(f, "f")
        self._v.append(v)
        self._f.append(f)

    def __len__(self) -> int:
        return len(self._v)

    @property
    def velocities(self) -> np.ndarray:
        """(n,) recorded approach velocities [m/s] (copy)."""
        return np.array(self._v)

    @property
    def forces(self) -> np.ndarray:
        """(n,) recorded impact forces [N] (copy)."""
        return np.array(self._f)

    def n_distinct(self) -> int:
        """Number of distinct approach velocities (within ``DISTINCT_VELOCITY_TOL``)."""
        if not self._v:
            return 0
        v = np.sort(self._v)
        return 1 + int(np.sum(np.diff(v) > DISTINCT_VELOCITY_TOL))

    def fit(self, last: int | None = None) -> ImpactFit | None:
        """Least-squares line through all pairs (the ``last`` ones if given), or None with fewer
        than 2 distinct velocities."""
        return _line(np.array(self._v[-last:] if last else self._v), np.array(self._f[-last:] if last else self._f))

    def trusted_fit(self) -> ImpactFit | None:
        """The longest run of the most recent pairs (at most ``TRUST_WINDOW``, at least
        ``TRUST_MIN_POINTS``) whose fit can be trusted (:meth:`_trusted`), else None. Older pairs
        are dropped first: the world may have changed since, and an early pair may lie off the
        line the later ones follow (a touch too slow to cross the detection threshold at once,
        whose force then built up under the low-gain controller: one such pair, 2.9 N at 0.032 m/s
        against 2.4 N at 0.042 m/s, kept a good line of later pairs untrusted for a whole run)."""
        n = min(len(self._v), TRUST_WINDOW)
        for k in range(n, TRUST_MIN_POINTS - 1, -1):
            fit = self._trusted(np.array(self._v[-k:]), np.array(self._f[-k:]))
            if fit is not None:
                return fit
        return None

    @staticmethod
    def _trusted(v: np.ndarray, f: np.ndarray) -> ImpactFit | None:
        """The fit of these pairs if it can be trusted: velocities spanning ``MIN_FIT_SPAN_MPS``, a
        physically plausible slope (``TRUST_SLOPE``), residuals (RMS) within ``TRUST_RMS_N`` or
        15 % of the mean force, whichever is larger, and a known slope."""
        fit = _line(v, f)
        if fit is None or fit.n < TRUST_MIN_POINTS or np.ptp(v) < MIN_FIT_SPAN_MPS:
            return None
        if not TRUST_SLOPE[0] <= fit.slope <= TRUST_SLOPE[1]:
            return None
        resid = f - (fit.slope * v + fit.intercept)
        rms = float(np.sqrt(np.mean(resid**2)))
        if rms > max(TRUST_RMS_N, 0.15 * float(np.mean(np.abs(f)))):
            return None
        # The slope must be known: its standard error within TRUST_SLOPE_SE of it (points a hair
        # apart give any slope; the noise floor keeps an exact-looking fit honest).
        sxx = float(np.sum((v - v.mean()) ** 2))
        s2 = max(float(resid @ resid) / max(fit.n - 2, 1), TRUST_NOISE_N**2)
        return fit if math.sqrt(s2 / sxx) <= TRUST_SLOPE_SE * fit.slope else None

    def velocity_for(
        self, force_target: float, current_v: float, beta: float, v_min: float, v_max: float
    ) -> float:
        """Approach velocity [m/s] to use for a target impact force [N].

        With a usable fit (velocities spanning >= ``MIN_FIT_SPAN_MPS``, slope > 0): the inverse
        (force_target - intercept) / slope, clipped to [v_min, v_max]. Otherwise the update rule
        :func:`update_velocity` from ``current_v`` with the last measured force; with no
        measurement at all, ``current_v`` clipped to the range.
        """
        force_target = _num(force_target, "force_target")
        current_v = _num(current_v, "current_v")
        beta = _num(beta, "beta", nonneg=True)
        lo, hi = _range(v_min, v_max)
        fit = self.fit()
        # A line through velocities a hair apart extrapolates noise: use it only over a real span.
        if fit is not None and fit.slope > 0.0 and np.ptp(self._v) >= MIN_FIT_SPAN_MPS:
            return float(min(max((force_target - fit.intercept) / fit.slope, lo), hi))
        if self._f:
            return update_velocity(current_v, force_target, self._f[-1], beta, lo, hi)
        return float(min(max(current_v, lo), hi))

    def to_dict(self) -> dict[str, list[float]]:
        """Plain-list form for JSON: ``{"velocities": [...], "forces": [...]}``."""
        return {"velocities": list(self._v), "forces": list(self._f)}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ImpactModel:
        """Inverse of :meth:`to_dict` (validates every pair)."""
        try:
            vs, fs = list(data["velocities"]), list(data["forces"])
        except (KeyError, TypeError) as exc:
            raise ValueError("data must have lists 'velocities' and 'forces'") from exc
        if len(vs) != len(fs):
            raise ValueError(f"velocities and forces must have equal length, got {len(vs)} and {len(fs)}")
        model = cls()
        for v, f in zip(vs, fs):
            model.add(v, f)
        return model

    def __repr__(self) -> str:
        return f"ImpactModel(n={len(self)}, fit={self.fit()})"
