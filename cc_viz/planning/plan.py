"""The plan of one segment of P: direction, force axes, contact normal, anticipated regions, p_c
and the retimed timeline (Eqs. 5 to 7). One home for the rule, used by ``trial`` before each
segment and by the viewer to draw what the trial will do.

A segment is planned for the *pending* contact (the first one not yet detected), whichever
segment it ends in: the path enters its region C where the speed must have reached the approach
velocity v2 (an Approach event) and may leave it again (a Release: the zig-zag's first valley).
The region is tested with the belief widened to at least the settle distance v2 * settle_s, so the
arm has settled at v2 before the belief's mean however tight the belief is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from cc_viz.belief import region, tool_turn
from cc_viz.model.rotations import quat_to_matrix, turn_along
from cc_viz.planning import retiming, timeline
from cc_viz.planning.trajectory import Trajectory, Waypoint, build_trajectory

#: The path runs at the approach velocity for at least this long before the belief's mean [s].
SETTLE_S = 0.1
HOLD_M = 1e-9  # a segment shorter than this is a hold: no direction, no plan [m]


def planning_belief(belief: region.Belief, floor_m: float, lam: float) -> region.Belief:
    """The belief the plan tests the path against: its covariance widened so that the region's
    radius is at least ``floor_m`` [m] (the settle distance at the approach velocity) in every
    direction, and no wider: each of its axes shorter than that is lengthened to it, a longer
    one kept. (Added to every axis, floor^2 / lam, the radii summed in quadrature: a converged
    2.24 mm belief at 0.05 m/s was planned 8.0 mm wide instead of its own 6.3 mm, run at the
    approach velocity on every approach.)"""
    w, V = np.linalg.eigh(belief.cov)
    floor_var = floor_m**2 / lam
    if w[0] >= floor_var:
        return belief
    cov = (V * np.maximum(w, floor_var)) @ V.T
    return region.Belief(belief.mean, 0.5 * (cov + cov.T))


def normal_axis(direction: np.ndarray) -> int:
    """The world axis of a contact made moving along ``direction`` (its force axis afterwards)."""
    return int(np.argmax(np.abs(direction)))


def default_normal(direction: np.ndarray) -> np.ndarray:
    """The surface normal (unit, from the surface towards the tool) a contact made moving along
    ``direction`` has when its task gives none: against the motion's main world axis."""
    n = np.zeros(3)
    ax = normal_axis(direction)
    n[ax] = -np.sign(direction[ax]) or 1.0
    return n


def contact_normal(normal, direction: np.ndarray) -> np.ndarray:
    """A contact's unit normal (from the surface towards the tool): the task's ``normal`` (None:
    none given) or else ``default_normal`` of the ``direction`` it is made moving along."""
    return np.array(normal, float) if normal is not None else default_normal(direction)


def world_axis(n: np.ndarray) -> int | None:
    """The world axis a unit normal n lies along exactly, else None."""
    return int(np.argmax(np.abs(n))) if np.count_nonzero(n) == 1 else None


class ForceFrame(NamedTuple):
    """The force-controlled subspace of a step: ``frame`` (3, 3) orthonormal columns, the first
    ``axes.sum()`` of which (``axes`` (3,) bool) span it; ``force_n`` (3,) the force the tool
    applies on the environment there [N], world frame; ``projector`` S = F diag(axes) F^T;
    ``fading`` (3,) bool: those of the ``axes`` columns that span only contacts being released;
    ``fade_t0`` (3,): when the release a fading column belongs to began [s] (0 elsewhere)."""

    frame: np.ndarray
    axes: np.ndarray
    force_n: np.ndarray
    fading: np.ndarray
    fade_t0: np.ndarray

    @property
    def projector(self) -> np.ndarray:
        return (self.frame * self.axes) @ self.frame.T


#: A released normal within this of the kept span [rad] is a direction already controlled: it
#: fades nothing of its own.
SAME_DIRECTION = 1e-6
#: Singular values (or, release by release, the norm of what is left of a unit vector once the
#: columns before it are taken out) at or below this are no new direction: the rank tolerance.
RANK_TOL = 1e-9


def force_frame(waypoint: Waypoint, contacts: list[tuple[np.ndarray, float]],
                releasing: list[tuple[np.ndarray, float, float]] = ()) -> ForceFrame:
    """The segment's own world force axes (its target force on them) and the normals n of the
    active contacts, each pressed with P [N] (the tool applies -n P on the surface), as one
    force-controlled subspace; then the normals of contacts being ``releasing`` ((n, P, when the
    release began [s]), in that order), where they leave it, as the fading columns: each release
    its own column, with its own start, unless an earlier one's already spans it (that one's
    start is kept: a fading weight never rises again). A normal along a world axis the segment
    controls is the segment's (its target applies). World axes only: the world frame (the
    numbers of world-axis tasks); otherwise an orthonormal basis of the kept directions (SVD),
    then one fading column per release (Gram-Schmidt)."""
    dirs, force = [], np.array(waypoint.target_force_n, float)
    axes = np.array(waypoint.force_axes, bool)
    for n, press in contacts:
        k = world_axis(n)
        if k is not None:
            if not axes[k]:
                axes[k] = True
                force[k] = -n[k] * press
        else:
            dirs.append(np.asarray(n, float))
            force = force - np.asarray(n, float) * press
    t0 = np.zeros(3)
    if not dirs and all(world_axis(n) is not None for n, _, _ in releasing):
        fading = np.zeros(3, bool)
        for n, press, start in releasing:  # one still pressed along the same axis keeps it
            k = world_axis(n)
            if not axes[k] and not fading[k]:
                fading[k], force[k], t0[k] = True, -n[k] * press, start
        return ForceFrame(np.eye(3), axes | fading, force, fading, t0)
    span = _basis([*np.eye(3)[:, axes].T, *dirs])
    cols, k = span, span.shape[1]
    for n, press, start in releasing:  # the part of its normal the kept contacts do not control fades
        off = np.asarray(n, float) - span @ (span.T @ n)
        if np.linalg.norm(off) <= SAME_DIRECTION:
            continue
        force = force - off * press
        c = off / np.linalg.norm(off)
        for _ in range(2):  # twice: orthogonal to the columns before it to 1e-16
            c = c - cols @ (cols.T @ c)
        if np.linalg.norm(c) > RANK_TOL:
            t0[cols.shape[1]] = start
            cols = np.column_stack([cols, c / np.linalg.norm(c)])
    m = cols.shape[1]
    frame = np.column_stack([cols, _basis(list(np.eye(3) - cols @ cols.T))]) if m < 3 else cols
    return ForceFrame(frame, np.arange(3) < m, force, (np.arange(3) >= k) & (np.arange(3) < m), t0)


def _basis(vectors: list) -> np.ndarray:
    """(3, r): orthonormal columns spanning the vectors (rank r at RANK_TOL; (3, 0) for none)."""
    if not vectors:
        return np.zeros((3, 0))
    u, sv, _ = np.linalg.svd(np.column_stack(vectors))
    return u[:, :int(np.sum(sv > RANK_TOL))]


def direction(start_m: np.ndarray, end_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Unit direction (zeros for a hold) and length [m] of a straight segment."""
    delta = end_m - start_m
    length = float(np.linalg.norm(delta))
    return (delta / length if length > HOLD_M else np.zeros(3)), length


def segment_path(start_m: np.ndarray, waypoint: Waypoint, dt: float) -> Trajectory:
    """P's segment from ``start_m`` (where the tool is) to the waypoint, sampled every dt [s]."""
    return build_trajectory(start_m, waypoint.quat_wxyz, [waypoint], dt=dt)


def region_intervals(points: np.ndarray, belief: region.Belief, lam: float,
                     axes: np.ndarray, extra_cov: np.ndarray | None = None) -> list[tuple[int, int | None]]:
    """Every (enter, exit) sample index pair where the path is in the planning belief's region;
    exit None: it ends inside. Along force-controlled axes the tip sits where it presses, so only
    the motion axes are tested. ``extra_cov`` (N, 3, 3): what each sample adds to the belief's
    covariance (a turn's, :class:`Turn`), or None."""
    path = region.along_motion_axes(points, belief, axes)
    out, start = [], 0
    while start < len(points):
        cross = region.region_crossing(path, belief, lam, start, extra_cov)
        if cross.enter is None:
            break
        out.append((cross.enter, cross.exit))
        if cross.exit is None:
            break
        start = cross.exit + 1
    return out


def capped_approach_velocity(one: Trajectory, enter: int, v2: float) -> float:
    """v2 [m/s], lowered to P's own speed where the path enters the region at sample ``enter``,
    so the transition only slows the tool. A region entered at the segment's start (P at rest
    there: the cap of v2 only lowers P's later speed) keeps v2."""
    v_p = float(one.speed[enter])
    return min(v2, v_p) if enter > 0 and v_p > 0.0 else v2


def region_events(one: Trajectory, intervals, v2: float, T: float, cap_at_path_speed: bool = False,
                  ends_in_contact: bool = False) -> list:
    """The framework's retiming events of the intervals: reach v2 where the path enters (entering
    at the segment's start also caps the speed at v2), return to P's speed where it leaves. With
    ``cap_at_path_speed`` v2 is at most P's speed where the path enters
    (:func:`capped_approach_velocity`). On a segment that ends in the contact (``ends_in_contact``)
    the path does not leave: its contact lies ahead, late, and a late contact is met at v2 in the
    transition phase (a return to P's speed and gains there met it at speed: under the low gains
    the tip may still be short of the surface when the plan leaves the region)."""
    events = []
    for enter, leave in intervals:
        v = capped_approach_velocity(one, enter, v2) if cap_at_path_speed else v2
        events.append(retiming.Approach(s_c=float(one.s[enter]), v2=v, T=T))
        if leave is not None and not ends_in_contact:
            events.append(retiming.Release(s_e=float(one.s[leave]), T=T))
    return events


class Turn(NamedTuple):
    """The tool's turn over one segment as the pending contact's region test sees it.

    Attributes:
        start, end: (3, 3) the tool's orientation where the segment starts and ends (between them
            SLERP linear in path position, as the compiled step commands it).
        reference: (3, 3) the orientation the pending contact's belief holds at
            (:func:`contact_orientation`).
        tool_cov: (3, 3) the tool point's calibration covariance, tool frame [m^2].
    """

    start: np.ndarray
    end: np.ndarray
    reference: np.ndarray
    tool_cov: np.ndarray

    def extra_cov(self, fraction: np.ndarray) -> np.ndarray:
        """(N, 3, 3) [m^2] what the turn adds to the belief at fractions (N,) of the segment's path."""
        return tool_turn.turn_covariance(turn_along(self.start, self.end, fraction), self.reference, self.tool_cov)


def contact_orientation(a_m, b_m, R_a: np.ndarray, R_b: np.ndarray, mean_m) -> np.ndarray:
    """(3, 3) the orientation P has where its straight segment from a_m to b_m [m] (turning from
    R_a to R_b) passes nearest a belief's mean_m [m]: where the contact has been met on this path
    (a belief learned from detections has its mean there) or where a guess expects it."""
    d = np.asarray(b_m, float) - np.asarray(a_m, float)
    n2 = float(d @ d)
    u = float(np.clip((np.asarray(mean_m, float) - a_m) @ d / n2, 0.0, 1.0)) if n2 > HOLD_M**2 else 1.0
    return turn_along(R_a, R_b, [u])[0]


def pending_turn(segments, index: int, start_m, R_start: np.ndarray, pending: str,
                 belief: region.Belief) -> Turn | None:
    """The turn of segment ``index`` of ``segments`` (``trial.config.TrialSegment``s), which starts
    at start_m [m] with the orientation R_start, as the pending contact's region sees it; None when
    no orientation differs (the tool turns neither on it nor on the way to where the contact is met:
    every task without turns). The reference is on the segment expecting the contact (from its
    nominal start when that is a later one)."""
    R_end = quat_to_matrix(segments[index].waypoint.quat_wxyz)
    owner = next(k for k, s in enumerate(segments) if s.contact == pending)
    j = max(owner, index)
    a, R_a = (start_m, R_start) if j == index else (segments[j - 1].waypoint.position,
                                                    quat_to_matrix(segments[j - 1].waypoint.quat_wxyz))
    ref = contact_orientation(a, segments[j].waypoint.position, R_a, quat_to_matrix(segments[j].waypoint.quat_wxyz),
                              belief.mean)
    if max(np.abs(R_end - R_start).max(), np.abs(ref - R_start).max()) <= 1e-12:
        return None
    return Turn(np.array(R_start, float), R_end, ref, tool_turn.tool_cov(segments[owner].calibration_m))


def pending_intervals(one: Trajectory, belief: region.Belief, v2: float, lam: float, axes: np.ndarray,
                      settle_s: float = SETTLE_S, turn: Turn | None = None) -> list[tuple[int, int | None]]:
    """The region intervals of the pending contact on one segment's path (settle widening applied;
    where the tool turns, the calibration uncertainty the turn adds, :class:`Turn`)."""
    extra = None if turn is None else turn.extra_cov(one.s / one.s[-1])
    return region_intervals(one.position, planning_belief(belief, v2 * settle_s, lam), lam, axes, extra)


def region_beyond_end(one: Trajectory, belief: region.Belief, v2: float, lam: float, axes: np.ndarray,
                      reach_m: float, settle_s: float = SETTLE_S) -> bool:
    """Whether the pending contact's region lies ahead past the segment's end, within reach_m [m]
    along its direction (a contact believed beyond P's end: the late-contact case). No turn's term:
    there the tool keeps the end's orientation, the one a mean beyond the end is referred to."""
    d = one.position[-1] - one.position[0]
    n = float(np.linalg.norm(d))
    if n <= HOLD_M:
        return False
    ahead = one.position[-1] + np.outer(np.linspace(0.0, reach_m, 64), d / n)
    b = planning_belief(belief, v2 * settle_s, lam)
    return bool(region.in_region(region.along_motion_axes(ahead, b, axes), b, lam).any())


@dataclass(frozen=True)
class SegmentPlan:
    """What a trial follows on one segment.

    Attributes:
        start_m: (3,) where the segment starts (where the tool was held) [m].
        direction: (3,) unit direction, zeros for a hold. length_m: its length [m].
        rotation: (3, 3) target orientation of the segment.
        path: the segment of P (None for a hold). timing: its retimed timeline (None for a hold).
        windows: the blend windows alpha follows (Eq. 6), releases kept on time.
        intervals: (enter, exit) sample indices of the pending contact's region on ``path``.
    """

    start_m: np.ndarray
    direction: np.ndarray
    length_m: float
    rotation: np.ndarray
    path: Trajectory | None = None
    timing: timeline.Timing | None = None
    windows: tuple = ()
    intervals: tuple = ()


def plan_segment(start_m: np.ndarray, waypoint: Waypoint, rotation: np.ndarray, expects: str | None,
                 events_and_intervals, T: float, dt: float) -> SegmentPlan:
    """Plan one segment. ``events_and_intervals(one)`` gives the controller's retiming events and
    region intervals on the segment's path ``one`` (``policies``); T is the blend window [s]."""
    d, length = direction(start_m, waypoint.position)
    plan = SegmentPlan(start_m=start_m, direction=d, length_m=length, rotation=rotation)
    if length <= HOLD_M:
        return plan  # a hold: stay put for the segment's duration
    one = segment_path(start_m, waypoint, dt)
    events, intervals, follow = events_and_intervals(one)
    timing = retiming.retime(one.t, one.s, events, v_nom=one.speed, dt=dt, end="clip" if expects else "stop")
    windows = tuple(release_on_time(w, events, timing, T) for w in timing.windows) if follow else ()
    return SegmentPlan(start_m=start_m, direction=d, length_m=length, rotation=rotation,
                       path=one, timing=timing, windows=windows, intervals=tuple(intervals))


def release_on_time(w: timeline.Window, events: list, timing: timeline.Timing, T: float) -> timeline.Window:
    """A release the retimer skipped or squeezed (no speed change needed, or no room before the
    path's end) still blends the controller back out: over T from where the path leaves the region."""
    if w.kind != "release" or w.duration >= T:
        return w
    s_e = events[w.event_index].s_e
    t0 = float(timing.t[min(int(np.searchsorted(timing.s, s_e)), len(timing.t) - 1)])
    return w._replace(t_start=t0, t_end=t0 + T, duration=T)


class NominalSegment(NamedTuple):
    """One segment of P as a trial without early or late contacts meets it."""

    path: Trajectory | None   # None: a hold
    pending: str | None       # the contact planned for on it
    axes: np.ndarray          # (3, 3) projection on the force-controlled directions the region test ignores
    normal: np.ndarray | None = None  # (3,) the normal of the contact made at its end (None: none made)
    start_rotation: np.ndarray | None = None  # (3, 3) the tool's orientation where it starts


def nominal_segments(segments, start_m, dt: float, start_quat_wxyz) -> list[NominalSegment]:
    """P segment by segment, each contact made at the end of the segment expecting it and
    released where a segment says (the viewer's picture of the plan). ``segments``:
    ``trial.config.TrialSegment``s; start_m, start_quat_wxyz: the pose P starts from."""
    order = [s.contact for s in segments if s.contact]
    made, active, p = set(), {}, np.asarray(start_m, float)
    R = quat_to_matrix(start_quat_wxyz)
    out = []
    for seg in segments:
        wp = seg.waypoint
        for name in seg.release:
            active.pop(name, None)
        d, length = direction(p, wp.position)
        pending = next((n for n in order if n not in made), None)
        normal = contact_normal(seg.normal, d) if seg.contact else None
        out.append(NominalSegment(segment_path(p, wp, dt) if length > HOLD_M else None, pending,
                                  force_frame(wp, list(active.values())).projector, normal, R))
        if seg.contact:
            made.add(seg.contact)
            active[seg.contact] = (normal, 0.0)
        p, R = wp.position, quat_to_matrix(wp.quat_wxyz)
    return out
