"""Reachability: can the Panda put the tool at a point with a given orientation (inverse kinematics)?

One shared ArmDynamics (Pinocchio, loaded on first use), used under a lock because tasks may be
validated from GUI callback threads; results are cached per distinct pose for the process.
"""

from __future__ import annotations

import threading
from typing import Any

import numpy as np

from cc_viz.model import rotations

#: A pose is reachable when inverse kinematics gets its error (position [m] + rotation [rad])
#: below this.
REACH_TOL = 1e-4
_ARM = None
_ARM_LOCK = threading.Lock()  # tasks may be validated from GUI callback threads; one shared model
_REACH_CACHE: dict[tuple[tuple[float, ...], tuple[float, ...]], float] = {}


def _arm():
    global _ARM
    if _ARM is None:
        from cc_viz.model.dynamics import ArmDynamics  # Pinocchio, loaded only when a task is checked

        _ARM = ArmDynamics()
    return _ARM


def reach_error(p: Any, quat_wxyz: Any) -> float:
    """Smallest IK pose error (position [m] + rotation [rad]) for the tool at p with quat_wxyz.

    Cached per distinct (point, orientation) for the life of the process; one shared ArmDynamics,
    used under a lock (thread-safe).
    """
    key = (tuple(float(x) for x in p), tuple(float(x) for x in quat_wxyz))
    with _ARM_LOCK:
        return _reach_error_locked(key)


def _reach_error_locked(key: tuple[tuple[float, ...], tuple[float, ...]]) -> float:
    if key not in _REACH_CACHE:
        arm, pt, R = _arm(), np.array(key[0]), rotations.quat_to_matrix(key[1])
        _REACH_CACHE[key] = float(arm.solve_ik_seeded(pt, R, tol=REACH_TOL)[1])
    return _REACH_CACHE[key]
