"""Pacing: how many control steps the simulation thread runs now so that trial time advances at
``speed`` x wall time. Only the sleeps depend on the wall clock; simulated time, and so every
number a trial produces, is the same at any speed."""

from __future__ import annotations

import math
import time

#: Steps per batch at most, so commands are never more than ~50 ms late.
MAX_BATCH = 200
#: Steps per batch at speed math.inf (as fast as the CPU allows).
FLAT_OUT_BATCH = 50


class Pacer:
    """Keeps trial time = speed x wall time from an anchor, re-anchored by :meth:`restart` (a new
    trial, a new speed, a pause) and whenever the CPU cannot keep up (no debt piles up)."""

    def __init__(self, speed: float):
        self.speed = speed
        self._anchor: tuple[float, float] | None = None  # (wall time, trial time) pacing origin

    def restart(self) -> None:
        self._anchor = None

    def steps_due(self, trial_t: float, dt: float) -> int:
        """Control steps to run now, the trial being at ``trial_t`` [s] with steps of ``dt`` [s]."""
        if math.isinf(self.speed):
            return FLAT_OUT_BATCH
        now = time.monotonic()
        if self._anchor is None:
            self._anchor = (now, trial_t)
        wall0, t0 = self._anchor
        due = int(((now - wall0) * self.speed - (trial_t - t0)) / dt)
        if due > MAX_BATCH:  # the CPU cannot keep up: run flat out without piling up a debt
            self._anchor = (now, trial_t)
            return MAX_BATCH
        return max(due, 0)
