"""Drawing helpers over the 3D scene, fed with plain numpy arrays.

- :class:`BeliefOverlay`: one contact belief: the anticipated-contact region as a translucent
  ellipsoid, its mean, and the true contact points met so far.
- :class:`NormalOverlay`: one contact's surface normal, as an arrow at its belief's mean until it
  is made, then at the true contact point.
- :class:`PathOverlay`: the target path (grey), the parts inside each contact's region in that
  contact's colour, and each boundary point p_c.

The trace and the forces of the running trial are :mod:`cc_viz.viz.trace_overlays`'.

Colours are viser colours: a 3-tuple of ints 0-255 or floats 0-1. Positions are world frame [m],
quaternions wxyz.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser

from cc_viz.belief import region

PATH_RGB = (150, 150, 150)


def rgb_uint8(color) -> np.ndarray:
    """A viser colour (ints 0-255 or floats 0-1) -> (3,) uint8, the way viser reads it."""
    c = np.asarray(color)
    if c.dtype == np.uint8:
        return c.reshape(3)
    if np.issubdtype(c.dtype, np.floating):
        return np.clip(c * 255.0, 0, 255).astype(np.uint8).reshape(3)
    return np.clip(c, 0, 255).astype(np.uint8).reshape(3)


def ellipsoid_from_covariance(cov: np.ndarray, lam: float) -> tuple[np.ndarray, np.ndarray]:
    """Semi-axes and orientation of {p : (p - mu)^T cov^-1 (p - mu) <= lam}.

    Args:
        cov: (3, 3) symmetric positive definite covariance [m^2].
        lam: the region's chi-square threshold (dimensionless).

    Returns:
        semi_axes (3,) [m] and wxyz (4,): the rotation whose columns are the axes (det +1).
    """
    e = region.ellipsoid(region.Belief(np.zeros(3), np.asarray(cov, dtype=float)), lam)
    return e.semi_axes, e.quat_wxyz


def line_segments(points: np.ndarray) -> np.ndarray:
    """(N, 3) polyline -> (N-1, 2, 3) segments."""
    return np.stack([points[:-1], points[1:]], axis=1)


class _Group:
    """An overlay whose nodes all hang under one frame, ``self.root``: shown, hidden, removed together."""

    root: object

    @property
    def visible(self) -> bool:
        return self.root.visible

    @visible.setter
    def visible(self, visible: bool) -> None:
        self.root.visible = visible

    def remove(self) -> None:
        self.root.remove()


class BeliefOverlay(_Group):
    """One contact's belief: region ellipsoid (opacity ~0.3), mean marker, true contact points.

    Nodes: ``<name>/region`` (unit icosphere scaled by the semi-axes), ``<name>/mean``,
    ``<name>/true_points`` (point cloud, world frame). ``name`` itself is a frame holding them.

    Args:
        server: the viser server.
        name: scene node path, e.g. "/beliefs/table".
        color: the contact's colour.
        opacity: the ellipsoid's opacity.
        mean_radius_m, point_size_m: marker sizes [m].
    """

    def __init__(self, server: viser.ViserServer, name: str, color, *, opacity: float = 0.3,
                 mean_radius_m: float = 0.007, point_size_m: float = 0.012) -> None:
        self.server = server
        self.name = name
        self.color = tuple(int(c) for c in rgb_uint8(color))
        api = server.scene
        self.root = api.add_frame(name, show_axes=False)
        self.ellipsoid = api.add_icosphere(f"{name}/region", radius=1.0, color=self.color, subdivisions=3,
                                           opacity=opacity, scale=(0.01, 0.01, 0.01), cast_shadow=False,
                                           receive_shadow=False)
        self.mean = api.add_icosphere(f"{name}/mean", radius=mean_radius_m, color=self.color, subdivisions=2)
        dark = tuple(int(0.6 * c) for c in self.color)
        self._points = np.zeros((0, 3), dtype=np.float32)
        self._true = api.add_point_cloud(f"{name}/true_points", self._points, dark, point_size=point_size_m,
                                         point_shape="circle", visible=False)

    def set(self, center: np.ndarray, semi_axes: np.ndarray, wxyz: np.ndarray) -> None:
        """Place the region: centre (3,) [m], semi-axes (3,) [m] along the columns of wxyz's rotation."""
        with self.server.atomic():
            self.ellipsoid.position = center
            self.ellipsoid.wxyz = wxyz
            self.ellipsoid.scale = tuple(float(a) for a in np.maximum(semi_axes, 1e-6))
            self.mean.position = center

    def set_from_covariance(self, mean: np.ndarray, cov: np.ndarray, lam: float) -> None:
        """Place the region from a Gaussian belief: mean (3,) [m], cov (3, 3) [m^2], threshold lam."""
        semi_axes, wxyz = ellipsoid_from_covariance(cov, lam)
        self.set(mean, semi_axes, wxyz)

    def add_true_point(self, p: np.ndarray) -> None:
        """Add a true (ground-truth) contact point (3,) [m]."""
        self._points = np.vstack([self._points, np.asarray(p, dtype=np.float32).reshape(1, 3)])
        self._true.points = self._points
        self._true.visible = True

    def clear_true_points(self) -> None:
        self._points = np.zeros((0, 3), dtype=np.float32)
        self._true.visible = False
        self._true.points = self._points

    @property
    def true_points(self) -> np.ndarray:
        """(K, 3) the true contact points added so far [m]."""
        return self._points.copy()


class NormalOverlay(_Group):
    """One contact's surface normal (unit, from the surface towards the tool, world frame) as an arrow.

    Nodes under ``name`` (e.g. "/contacts/table"): ``normal``, from the belief's mean along the
    normal the plan gives the contact (the task's ``normal``, else against its approach's main
    world axis: ``plan.contact_normal``), in the contact's colour, shown until the contact is
    made; then ``normal_at_contact`` instead, from MuJoCo's contact point on the surface along the
    normal force control used after it, darker, and grey once a segment broke it. Each is one
    arrow of ``length_m``: its ``points`` (1, 2, 3) are (start, end) [m].
    """

    RELEASED_RGB = (140, 140, 140)

    def __init__(self, server: viser.ViserServer, name: str, color, *, length_m: float = 0.08) -> None:
        self.server = server
        self.name = name
        self.length_m = float(length_m)
        self.color = tuple(int(c) for c in rgb_uint8(color))
        self.met_color = tuple(int(0.6 * c) for c in self.color)
        api = server.scene
        self.root = api.add_frame(name, show_axes=False)
        none = np.zeros((1, 2, 3), dtype=np.float32)
        style = dict(shaft_radius=0.003, head_radius=0.008, head_length=0.018)
        self.planned = api.add_arrows(f"{name}/normal", none, self.color, **style, visible=False)
        self.at_contact = api.add_arrows(f"{name}/normal_at_contact", none, self.met_color, **style, visible=False)
        self._has_planned = False
        self._met_key = None

    def _arrow(self, origin, normal) -> np.ndarray:
        o = np.asarray(origin, dtype=float).reshape(3)
        n = np.asarray(normal, dtype=float).reshape(3)
        return np.stack([o, o + self.length_m * n / np.linalg.norm(n)])[None].astype(np.float32)

    def set_planned(self, origin: np.ndarray, normal: np.ndarray | None) -> None:
        """The planned normal (3,) (None: the contact has none) from ``origin`` (3,) [m]."""
        with self.server.atomic():
            self._has_planned = normal is not None
            if normal is not None:
                self.planned.points = self._arrow(origin, normal)
            self.planned.visible = self._has_planned and self._met_key is None

    def set_at_contact(self, point: np.ndarray | None, normal: np.ndarray | None, released: bool = False) -> None:
        """The made contact's normal from its contact point (3,) [m]; None: not made (the planned
        one shows); ``released``: a segment broke it (drawn grey)."""
        key = None if point is None or normal is None else (np.asarray(point).tobytes(), np.asarray(normal).tobytes(),
                                                            bool(released))
        if key == self._met_key:
            return
        self._met_key = key
        with self.server.atomic():
            self.at_contact.visible = key is not None
            if key is not None:
                self.at_contact.points = self._arrow(point, normal)
                self.at_contact.colors = np.array(self.RELEASED_RGB if released else self.met_color, np.uint8)
            self.planned.visible = self._has_planned and key is None

    @property
    def made(self) -> bool:
        """Whether the contact arrow is drawn (the contact was made in the trial shown)."""
        return self._met_key is not None

    @property
    def released(self) -> bool:
        """Whether the contact arrow is drawn as broken (grey)."""
        return self._met_key is not None and self._met_key[2]

    def runs_up(self, tool_m: np.ndarray, within_m: float = 0.05) -> bool:
        """Whether the contact arrow is drawn for a contact made and not broken with the tool's tip
        centre ``tool_m`` (3,) [m] within ``within_m`` of its start (the arrow runs up the tool)."""
        if self._met_key is None or self._met_key[2]:
            return False
        start = self.at_contact.points[0, 0]
        return bool(np.linalg.norm(np.asarray(tool_m, float) - start) <= within_m)


class PathOverlay(_Group):
    """The target path, the parts inside each anticipated region, and the boundary points p_c.

    Nodes under ``name``: ``path`` (grey segments), ``inside_<k>`` (contact k's colour, thicker),
    ``p_c_<k>`` (a sphere). Thicknesses are in screen pixels.
    """

    def __init__(self, server: viser.ViserServer, name: str = "/path", *, color=PATH_RGB,
                 thickness_px: float = 2.0, highlight_px: float = 5.0, marker_radius_m: float = 0.009) -> None:
        self.server = server
        self.name = name
        self.color = rgb_uint8(color)
        self.thickness_px = thickness_px
        self.highlight_px = highlight_px
        self.marker_radius_m = marker_radius_m
        self.root = server.scene.add_frame(name, show_axes=False)
        self.path: viser.SceneNodeHandle | None = None
        self.inside: list[viser.SceneNodeHandle] = []
        self.markers: list[viser.SceneNodeHandle | None] = []

    def clear(self) -> None:
        """Remove the drawn path (the overlay stays usable)."""
        for h in [self.path, *self.inside, *self.markers]:
            if h is not None:
                h.remove()
        self.path, self.inside, self.markers = None, [], []

    def set_path(self, points: np.ndarray, inside_masks: Sequence[np.ndarray] = (), colors: Sequence = (),
                 p_c: Sequence[np.ndarray | None] = ()) -> None:
        """Draw a path.

        Args:
            points: (N, 3) path positions [m], in order.
            inside_masks: per contact, (N,) bool: point i lies inside that contact's region. A
                segment is highlighted when either end is inside.
            colors: per contact, its colour.
            p_c: per contact, the boundary point (3,) [m] where the path enters the region, or
                None if it never does.
        """
        pts = np.asarray(points, dtype=np.float32).reshape(-1, 3)
        if len(inside_masks) != len(colors) or (len(p_c) and len(p_c) != len(colors)):
            raise ValueError(f"{len(inside_masks)} masks, {len(colors)} colours and {len(p_c)} p_c points: "
                             "give one of each per contact")
        api = self.server.scene
        with self.server.atomic():
            self.clear()
            segs = line_segments(pts) if len(pts) >= 2 else np.zeros((0, 2, 3), np.float32)
            self.path = api.add_line_segments(
                f"{self.name}/path", segs, np.broadcast_to(self.color, segs.shape).copy(),
                thickness=self.thickness_px, thickness_units="screen", visible=len(segs) > 0)
            for k, (mask, color) in enumerate(zip(inside_masks, colors)):
                mask = np.asarray(mask, dtype=bool).reshape(-1)
                if mask.shape != (len(pts),):
                    raise ValueError(f"inside_masks[{k}] has shape {mask.shape}, expected ({len(pts)},)")
                sel = mask[:-1] | mask[1:] if len(segs) else np.zeros(0, bool)
                hs = segs[sel]
                self.inside.append(api.add_line_segments(
                    f"{self.name}/inside_{k}", hs, np.broadcast_to(rgb_uint8(color), hs.shape).copy(),
                    thickness=self.highlight_px, thickness_units="screen", visible=len(hs) > 0))
            for k, p in enumerate(p_c):
                if p is None:
                    self.markers.append(None)
                    continue
                self.markers.append(api.add_icosphere(
                    f"{self.name}/p_c_{k}", radius=self.marker_radius_m,
                    color=tuple(int(c) for c in rgb_uint8(colors[k])), subdivisions=2,
                    position=np.asarray(p, dtype=float).reshape(3)))


