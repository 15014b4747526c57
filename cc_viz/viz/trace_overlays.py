"""What the running trial leaves in the 3D scene as it goes, fed with plain numpy arrays:

- :class:`TraceOverlay`: the actual end-effector trace, coloured by phase (:data:`PHASE_COLORS`),
  buffered and bounded.
- :class:`ForceOverlay`: the wrist force and MuJoCo's contact forces as arrows, contact points.

(The plan and the beliefs are :mod:`cc_viz.viz.overlays`'.) Positions are world frame [m].
"""

from __future__ import annotations

import numpy as np
import viser

from cc_viz.control.phases import PHASE_RGB
from cc_viz.viz.overlays import line_segments

# End-effector trace colours by phase [RGB 0-255], indexed by the phase int.
PHASE_COLORS = np.array(PHASE_RGB, dtype=np.uint8)
_UNKNOWN_PHASE_RGB = np.array((128, 128, 128), dtype=np.uint8)


class TraceOverlay:
    """The end-effector's actual trace, one line segment per step, coloured by phase.

    ``append`` only buffers; the drawing is pushed to the browser every ``flush_every`` appends
    (or on :meth:`flush`). At most ``max_points`` points are kept: when full, the oldest tenth is
    dropped. A segment takes the colour of the phase at its end point; phases outside
    :data:`PHASE_COLORS` are drawn grey.

    Args:
        server: the viser server.
        name: scene node path.
        max_points: bound on the kept points.
        flush_every: push after this many appends.
        thickness_px: line width in screen pixels.
        palette: (P, 3) uint8 colours indexed by phase.
    """

    def __init__(self, server: viser.ViserServer, name: str = "/trace", *, max_points: int = 5000,
                 flush_every: int = 10, thickness_px: float = 3.0, palette: np.ndarray = PHASE_COLORS) -> None:
        if max_points < 2 or flush_every < 1:
            raise ValueError(f"need max_points >= 2 and flush_every >= 1, got {max_points}, {flush_every}")
        self.server = server
        self.name = name
        self.max_points = max_points
        self.flush_every = flush_every
        self.palette = np.vstack([np.asarray(palette, dtype=np.uint8), _UNKNOWN_PHASE_RGB])
        self._pts = np.zeros((max_points, 3), dtype=np.float32)
        self._phase = np.zeros(max_points, dtype=np.int64)
        self._n = 0
        self._pending = 0
        self.handle = server.scene.add_line_segments(
            name, np.zeros((0, 2, 3), np.float32), np.zeros((0, 2, 3), np.uint8), thickness=thickness_px,
            thickness_units="screen", visible=False)
        self._visible = True

    def __len__(self) -> int:
        return self._n

    @property
    def points(self) -> np.ndarray:
        """(n, 3) the kept points [m], oldest first."""
        return self._pts[:self._n].copy()

    @property
    def phases(self) -> np.ndarray:
        return self._phase[:self._n].copy()

    def append(self, point: np.ndarray, phase: int) -> None:
        """Buffer one end-effector position (3,) [m] in the given phase; push every flush_every."""
        if self._n == self.max_points:
            drop = max(1, self.max_points // 10)
            self._pts[:-drop] = self._pts[drop:]
            self._phase[:-drop] = self._phase[drop:]
            self._n -= drop
        self._pts[self._n] = point
        self._phase[self._n] = phase
        self._n += 1
        self._pending += 1
        if self._pending >= self.flush_every:
            self.flush()

    def flush(self) -> None:
        """Push the buffered trace to the browser now."""
        self._pending = 0
        n = self._n
        if n < 2:
            self.handle.visible = False
            return
        ph = self._phase[1:n]
        idx = np.where((ph >= 0) & (ph < len(self.palette) - 1), ph, len(self.palette) - 1)
        rgb = self.palette[idx]
        with self.server.atomic():
            self.handle.points = line_segments(self._pts[:n])
            self.handle.colors = np.repeat(rgb[:, None, :], 2, axis=1)
            self.handle.visible = self._visible

    def clear(self) -> None:
        """Forget the trace (e.g. at the start of a trial)."""
        self._n = 0
        self._pending = 0
        self.handle.visible = False

    @property
    def visible(self) -> bool:
        return self._visible

    @visible.setter
    def visible(self, visible: bool) -> None:
        self._visible = visible
        self.handle.visible = visible and self._n >= 2

    def remove(self) -> None:
        self.handle.remove()


class ForceOverlay:
    """The wrist force as an arrow at the tool tip, and each contact MuJoCo reports as a marker with
    its force arrow; the two parts are shown or hidden separately (``show_wrist``, ``show_contacts``).

    Arrows are ``scale_m_per_n`` long per newton (10 N: 5 cm, inside the see-through tool) and drawn
    only above ``min_force_n``, so free motion shows nothing. Both are forces *on the robot* (world
    frame): at one tip contact the wrist arrow (thin, from the tip's centre) is the contact arrow
    (thick, from the contact point) moved up by the tip's radius, MuJoCo's sum and the sensor agreeing.

    Nodes: ``<name>/wrist`` (arrows), ``<name>/contact_forces`` (arrows), ``<name>/contact_points``.
    """

    WRIST_RGB = (255, 140, 0)
    CONTACT_RGB = (230, 20, 20)

    def __init__(self, server: viser.ViserServer, name: str = "/forces", *, scale_m_per_n: float = 0.005,
                 min_force_n: float = 0.2, point_size_m: float = 0.012) -> None:
        self.server = server
        self.scale = float(scale_m_per_n)
        self.min_force_n = float(min_force_n)
        api = server.scene
        self.root = api.add_frame(name, show_axes=False)
        none = np.zeros((1, 2, 3), dtype=np.float32)
        self.wrist = api.add_arrows(f"{name}/wrist", none, self.WRIST_RGB, shaft_radius=0.003, head_radius=0.007,
                                    head_length=0.012, visible=False)
        self.contact_forces = api.add_arrows(f"{name}/contact_forces", none, self.CONTACT_RGB, shaft_radius=0.005,
                                             head_radius=0.011, head_length=0.015, visible=False)
        self.contact_points = api.add_point_cloud(f"{name}/contact_points", np.zeros((1, 3), np.float32),
                                                  self.CONTACT_RGB, point_size=point_size_m, point_shape="circle",
                                                  visible=False)
        self.show_wrist = False
        self.show_contacts = False
        self.n_contacts = 0           # contacts drawn in the last update (for tests)
        self._key = None

    def _arrows(self, origins: np.ndarray, forces: np.ndarray) -> np.ndarray:
        keep = np.linalg.norm(forces, axis=1) >= self.min_force_n
        o = origins[keep]
        return np.stack([o, o + self.scale * forces[keep]], axis=1).astype(np.float32)

    def update(self, ee_position_m: np.ndarray, wrist_force_n: np.ndarray, contacts) -> None:
        """Draw one step's forces: tip (3,) [m], wrist force (3,) [N], ContactForce tuple."""
        wrist = self._arrows(np.reshape(ee_position_m, (1, 3)), np.reshape(wrist_force_n, (1, 3)))
        points = np.array([c.position_m for c in contacts], dtype=np.float32).reshape(-1, 3)
        arrows = self._arrows(points, np.array([c.force_n for c in contacts], dtype=float).reshape(-1, 3))
        self.n_contacts = len(points)
        key = (self.show_wrist, self.show_contacts, wrist.tobytes(), points.tobytes(), arrows.tobytes())
        if key == self._key:  # unchanged (a robot at rest): send nothing
            return
        self._key = key
        with self.server.atomic():
            self.wrist.visible = self.show_wrist and len(wrist) > 0
            if self.wrist.visible:
                self.wrist.points = wrist
            self.contact_points.visible = self.show_contacts and len(points) > 0
            if self.contact_points.visible:
                self.contact_points.points = points
            self.contact_forces.visible = self.show_contacts and len(arrows) > 0
            if self.contact_forces.visible:
                self.contact_forces.points = arrows

    def remove(self) -> None:
        self.root.remove()
