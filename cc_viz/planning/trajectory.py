"""Minimum-jerk target trajectory P: straight-line, rest-to-rest Cartesian pose segments.

Each segment goes from the previous waypoint to the next in ``duration_s`` with the minimum-jerk
progress r(u) = 10u^3 - 15u^4 + 6u^5, u = (t - t_k) / D_k:

    p(t) = (1 - r) p_k + r p_{k+1}        q(t) = slerp(q_k, q_{k+1}, r)

so position and orientation share one progress variable, speed and acceleration are zero at every
segment boundary, and the peak speed of a segment is 1.875 L / D. The arc length s is exact
(segments are straight). Angular velocity is expressed in the world frame.

Pure numpy; no simulator imports.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any, NamedTuple, Sequence

import numpy as np

from cc_viz.model.rotations import orientation_along, slerp
from cc_viz.util.checks import finite_float, finite_vector

__all__ = ["Pose", "Trajectory", "TrajectorySample", "Waypoint", "build_trajectory"]


def _quat(x: Any, name: str) -> np.ndarray:
    q = finite_vector(x, name, 4)
    norm = float(np.linalg.norm(q))
    if norm < 1e-9:
        raise ValueError(f"{name} must be a non-zero quaternion (wxyz), got {x!r}")
    return q / norm


def _readonly(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(frozen=True, eq=False)
class Waypoint:
    """The end pose of one trajectory segment and its control mode.

    Attributes:
        position: (3,) target end-effector position, world frame [m].
        quat_wxyz: (4,) target orientation, wxyz (normalised on construction).
        duration_s: segment duration [s], > 0.
        force_axes: (3,) bools, world x/y/z axes under force control during this segment.
        target_force_n: (3,) force the tool should apply along the force axes [N], world frame;
            must be 0 on axes not under force control.
    """

    position: Any
    quat_wxyz: Any
    duration_s: float
    force_axes: Any = (False, False, False)
    target_force_n: Any = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _readonly(finite_vector(self.position, "position", 3)))
        object.__setattr__(self, "quat_wxyz", _readonly(_quat(self.quat_wxyz, "quat_wxyz")))
        object.__setattr__(self, "duration_s", finite_float(self.duration_s, "duration_s", positive=True))
        axes = np.array(self.force_axes)
        if axes.shape != (3,) or not (axes.dtype == bool or np.all(np.isin(axes, (0, 1)))):
            raise ValueError(f"force_axes must be 3 booleans (world x, y, z), got {self.force_axes!r}")
        axes = axes.astype(bool)
        force = finite_vector(self.target_force_n, "target_force_n", 3)
        if np.any((force != 0.0) & ~axes):
            raise ValueError(
                f"target_force_n must be 0 on axes not under force control; got {force.tolist()} "
                f"with force_axes {axes.tolist()}"
            )
        object.__setattr__(self, "force_axes", _readonly(axes))
        object.__setattr__(self, "target_force_n", _readonly(force))


class Pose(NamedTuple):
    """A pose along the path: position (..., 3) world [m], quat_wxyz (..., 4)."""

    position: np.ndarray
    quat_wxyz: np.ndarray


def _per_sample():
    """A field of :class:`Trajectory` that has one value per sample: a :class:`TrajectorySample`'s
    fields are these, in order (one list of them, the Trajectory's)."""
    return field(metadata={"per_sample": True})


@dataclass(frozen=True, eq=False)
class Trajectory:
    """The sampled target trajectory P (arrays are read-only).

    Attributes:
        t: (N,) sample times [s], from 0; uniform within each segment (step ``D_k / round(D_k/dt)``,
            exactly ``dt`` when the durations are multiples of dt); boundaries are samples.
        position: (N, 3) [m]. velocity: (N, 3) [m/s]. acceleration: (N, 3) [m/s^2].
        quat_wxyz: (N, 4), consecutive samples in the same hemisphere.
        angular_velocity: (N, 3) world frame [rad/s].
        force_axes: (N, 3) bool. target_force_n: (N, 3) [N].
        segment: (N,) segment index; a boundary sample belongs to the segment it starts
            (the final sample to the last segment).
        s: (N,) arc length [m]. speed: (N,) ds/dt [m/s].
        boundary_times: (K+1,) segment start/end times [s].
        boundary_indices: (K+1,) sample index of each boundary.
        boundary_s: (K+1,) arc length at each boundary [m].
        knot_positions: (K+1, 3) start position and waypoint positions [m].
        knot_quats_wxyz: (K+1, 4) start and waypoint orientations (hemisphere-aligned).
        waypoints: the input waypoints.
    """

    t: np.ndarray = _per_sample()
    position: np.ndarray = _per_sample()
    velocity: np.ndarray = _per_sample()
    acceleration: np.ndarray = _per_sample()
    quat_wxyz: np.ndarray = _per_sample()
    angular_velocity: np.ndarray = _per_sample()
    force_axes: np.ndarray = _per_sample()
    target_force_n: np.ndarray = _per_sample()
    segment: np.ndarray = _per_sample()
    s: np.ndarray = _per_sample()
    speed: np.ndarray = _per_sample()
    boundary_times: np.ndarray
    boundary_indices: np.ndarray
    boundary_s: np.ndarray
    knot_positions: np.ndarray
    knot_quats_wxyz: np.ndarray
    waypoints: tuple[Waypoint, ...]

    @property
    def duration(self) -> float:
        """Total duration [s]."""
        return float(self.boundary_times[-1])

    @property
    def length(self) -> float:
        """Total path length [m]."""
        return float(self.boundary_s[-1])

    @property
    def n_segments(self) -> int:
        return len(self.waypoints)

    def sample(self, t: Any) -> TrajectorySample:
        """Evaluate the trajectory in closed form at time(s) t [s] (scalar or (N,)).

        Times before 0 or after the end are clamped (the robot rests at the end poses).
        """
        ta = np.asarray(t, dtype=float)
        if ta.ndim > 1 or not np.all(np.isfinite(ta)):
            raise ValueError(f"t must be a finite scalar or (N,) array [s], got shape {ta.shape}")
        out = _evaluate(self, np.atleast_1d(ta))
        if ta.ndim == 0:
            out = TrajectorySample(*(x[0] for x in out))
        return out

    def pose_at_s(self, s: Any) -> Pose:
        """Pose at arc length(s) s [m] (scalar or (N,)), clamped to [0, length].

        Position is exact along the straight segments; orientation is SLERP by arc-length
        fraction, which equals the time-parametrised orientation at the same point. A segment of
        zero length (pure rotation) cannot be resolved by arc length: its rotation appears as a
        jump at its arc length (the query returns the orientation before it).
        """
        sa = np.asarray(s, dtype=float)
        if sa.ndim > 1 or not np.all(np.isfinite(sa)):
            raise ValueError(f"s must be a finite scalar or (N,) array [m], got shape {sa.shape}")
        flat = np.clip(np.atleast_1d(sa), 0.0, self.length)
        sb = self.boundary_s
        k = np.clip(np.searchsorted(sb, flat, side="left") - 1, 0, len(sb) - 2)
        seg_len = sb[k + 1] - sb[k]
        r = np.where(seg_len > 0.0, (flat - sb[k]) / np.where(seg_len > 0.0, seg_len, 1.0), 1.0)
        r = np.clip(r, 0.0, 1.0)
        P = self.knot_positions
        pos = (1.0 - r)[:, None] * P[k] + r[:, None] * P[k + 1]
        quat = orientation_along(sb, self.knot_quats_wxyz, flat)
        if sa.ndim == 0:
            return Pose(pos[0], quat[0])
        return Pose(pos, quat)


TrajectorySample = NamedTuple("TrajectorySample", [(f.name, np.ndarray) for f in dataclasses.fields(Trajectory)
                                                  if f.metadata.get("per_sample")])
TrajectorySample.__doc__ = """The trajectory evaluated at time(s) t; leading shape () or (N,) as the query.

Attributes:
    t: time [s]. position: (..., 3) [m]. velocity: (..., 3) [m/s].
    acceleration: (..., 3) [m/s^2]. quat_wxyz: (..., 4). angular_velocity: (..., 3) world
    frame [rad/s]. force_axes: (..., 3) bool. target_force_n: (..., 3) [N].
    segment: segment index. s: arc length [m]. speed: ds/dt [m/s].
"""


def _progress(u: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk progress r(u) and its first two derivatives with respect to u."""
    r = u**3 * (10.0 - 15.0 * u + 6.0 * u**2)
    dr = 30.0 * u**2 * (1.0 - u) ** 2
    ddr = 60.0 * u * (1.0 - u) * (1.0 - 2.0 * u)
    return r, dr, ddr


def _relative_rotations(q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per segment: world-frame rotation axis (K, 3) and angle (K,) [rad] from q_k to q_{k+1}."""
    q0, q1 = q[:-1], q[1:]
    w0, v0 = q0[:, 0], q0[:, 1:]
    w1, v1 = q1[:, 0], q1[:, 1:]
    # d = q1 * conj(q0): the world-frame rotation taking q0 to q1.
    dw = w1 * w0 + np.sum(v1 * v0, axis=1)
    dv = -w1[:, None] * v0 + w0[:, None] * v1 - np.cross(v1, v0)
    dw = np.clip(dw, -1.0, 1.0)
    sin_half = np.linalg.norm(dv, axis=1)
    angle = 2.0 * np.arctan2(sin_half, dw)
    axis = np.where(sin_half[:, None] > 1e-15, dv / np.where(sin_half > 1e-15, sin_half, 1.0)[:, None], 0.0)
    return axis, angle


def _evaluate(traj: Trajectory, t: np.ndarray) -> TrajectorySample:
    return _evaluate_knots(
        t, traj.boundary_times, traj.knot_positions, traj.knot_quats_wxyz, traj.boundary_s,
        np.stack([w.force_axes for w in traj.waypoints]),
        np.stack([w.target_force_n for w in traj.waypoints]),
    )


def _evaluate_knots(t, Tb, P, Q, sb, axes, forces) -> TrajectorySample:
    K = len(Tb) - 1
    tc = np.clip(t, Tb[0], Tb[-1])
    k = np.clip(np.searchsorted(Tb, tc, side="right") - 1, 0, K - 1)
    D = Tb[k + 1] - Tb[k]
    u = np.clip((tc - Tb[k]) / D, 0.0, 1.0)
    r, dr, ddr = _progress(u)
    delta = P[k + 1] - P[k]
    position = (1.0 - r)[:, None] * P[k] + r[:, None] * P[k + 1]
    velocity = delta * (dr / D)[:, None]
    acceleration = delta * (ddr / D**2)[:, None]
    quat = slerp(Q[k], Q[k + 1], r)
    axis, angle = _relative_rotations(Q)
    angular_velocity = axis[k] * (angle[k] * dr / D)[:, None]
    seg_len = sb[1:] - sb[:-1]
    return TrajectorySample(
        t=tc, position=position, velocity=velocity, acceleration=acceleration, quat_wxyz=quat,
        angular_velocity=angular_velocity, force_axes=axes[k], target_force_n=forces[k], segment=k,
        s=sb[k] + seg_len[k] * r, speed=seg_len[k] * dr / D,
    )


def build_trajectory(
    start_position: Any, start_quat_wxyz: Any, waypoints: Sequence[Waypoint], dt: float = 0.001
) -> Trajectory:
    """Sample the minimum-jerk trajectory through ``waypoints`` from a start pose at rest.

    Args:
        start_position: (3,) start position, world frame [m].
        start_quat_wxyz: (4,) start orientation, wxyz.
        waypoints: one :class:`Waypoint` per segment (at least one).
        dt: nominal sample step [s], > 0; each segment gets round(D/dt) (>= 1) equal steps.

    Returns:
        The sampled :class:`Trajectory`; positions and orientations at the boundaries equal the
        knots exactly, and velocity/acceleration there are exactly zero.
    """
    p0 = finite_vector(start_position, "start_position", 3)
    q0 = _quat(start_quat_wxyz, "start_quat_wxyz")
    waypoints = tuple(waypoints)
    if not waypoints:
        raise ValueError("waypoints must contain at least one Waypoint")
    for i, w in enumerate(waypoints):
        if not isinstance(w, Waypoint):
            raise ValueError(f"waypoints[{i}] must be a Waypoint, got {type(w).__name__}")
    dt = finite_float(dt, "dt", positive=True)

    P = np.vstack([p0] + [w.position for w in waypoints])
    Q = np.vstack([q0] + [w.quat_wxyz for w in waypoints])
    for i in range(1, len(Q)):  # same hemisphere: slerp then never flips sign at a boundary
        if np.dot(Q[i - 1], Q[i]) < 0.0:
            Q[i] = -Q[i]
    durations = np.array([w.duration_s for w in waypoints])
    Tb = np.concatenate([[0.0], np.cumsum(durations)])
    sb = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(P, axis=0), axis=1))])
    steps = np.maximum(1, np.rint(durations / dt).astype(int))
    t = np.concatenate(
        [Tb[k] + (Tb[k + 1] - Tb[k]) * np.arange(n) / n for k, n in enumerate(steps)] + [Tb[-1:]]
    )
    idx = np.concatenate([[0], np.cumsum(steps)])
    t[idx] = Tb  # boundaries exactly
    axes = np.stack([w.force_axes for w in waypoints])
    forces = np.stack([w.target_force_n for w in waypoints])
    smp = _evaluate_knots(t, Tb, P, Q, sb, axes, forces)
    fields = [name for name in TrajectorySample._fields if name != "t"]
    arrays = {name: _readonly(np.array(getattr(smp, name))) for name in fields}
    return Trajectory(
        t=_readonly(t), **arrays, boundary_times=_readonly(Tb), boundary_indices=_readonly(idx),
        boundary_s=_readonly(sb), knot_positions=_readonly(P), knot_quats_wxyz=_readonly(Q),
        waypoints=waypoints,
    )
