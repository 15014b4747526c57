"""P sampled for drawing, with each contact's region and p_c as the trial plans them; the contact
colours. Used by the live app and by a recorded trial (``viz.record``)."""

from __future__ import annotations

import numpy as np

from cc_viz.belief import region
from cc_viz.planning import plan
from cc_viz.trial.config import trial_segments

#: P is sampled this finely for the path line and the regions on it [s].
PATH_DT_S = 0.01
#: One colour per expected contact (ellipsoid, mean, highlighted path, p_c) [RGB 0-255]; kept
#: apart from the phase colours of the trace (blue, amber, purple, red).
CONTACT_COLORS = ((0, 160, 160), (214, 60, 150), (110, 160, 30), (150, 100, 60), (90, 90, 200))


def contact_colors(n: int) -> list[tuple[int, int, int]]:
    return [CONTACT_COLORS[i % len(CONTACT_COLORS)] for i in range(n)]


class PathModel:
    """P sampled for drawing, with each contact's region and p_c as the trial plans them.

    The plan is ``cc_viz.planning.plan``'s, the trial's own: segment by segment for the pending contact
    (from the end of the segment ending in contact k-1 to the end of the one ending in contact
    k), with the belief widened to the settle distance at the next approach velocity and only
    the motion axes tested. Elsewhere a point is marked when it lies in the belief's region.
    """

    def __init__(self, task, scene=None):
        """``scene``: the task's compiled scene (``model.scene.Scene``), whose faces give a contact's
        normal when its task file gives none, as the trial takes them (None: the approach's axis)."""
        segments = self._trial_segments = trial_segments(task, None if scene is None else scene.face_normal)
        self.segments = plan.nominal_segments(segments, task.start_position_m, PATH_DT_S, task.orientation_wxyz)
        #: contact -> (3,) the unit normal it is planned with (the task's, else against the approach's main axis)
        self.normals = {seg.contact: nominal.normal for seg, nominal in zip(segments, self.segments) if seg.contact}
        paths = [s.path.position if s.path is not None else np.zeros((0, 3)) for s in self.segments]
        self.points = np.concatenate(paths)
        ends = np.cumsum([len(p) for p in paths])
        self._slices = [slice(e - len(p), e) for p, e in zip(paths, ends)]

    def regions(self, beliefs: dict[str, region.Belief], lam: float, names, approach_velocity: dict[str, float]):
        """Per contact: (inside mask over all points, p_c or None)."""
        masks, p_c = [], []
        for name in names:
            mask = region.in_region(self.points, beliefs[name], lam)
            first = None
            for i, (seg, where) in enumerate(zip(self.segments, self._slices)):
                if seg.pending != name or seg.path is None:
                    continue
                mask[where] = False
                turn = plan.pending_turn(self._trial_segments, i, seg.path.position[0], seg.start_rotation, name,
                                         beliefs[name])
                for enter, leave in plan.pending_intervals(seg.path, beliefs[name], approach_velocity[name], lam,
                                                           seg.axes, turn=turn):
                    mask[where][enter:leave] = True
                    first = self.points[where][enter] if first is None else first
            masks.append(mask)
            p_c.append(first)
        return masks, p_c
