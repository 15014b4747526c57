"""The 3D scene in the browser: the Panda's links posed from MuJoCo, and the environment's geoms.

Every robot body of the compiled model (name ``robot/<link>``) gets a frame node ``/robot/<link>``
whose pose is copied from ``data.xpos`` / ``data.xquat`` (both world frame, quaternions wxyz in
MuJoCo and viser alike) by :meth:`SceneView.update`. Under it hang the link's meshes: the URDF's
high-poly visual meshes (.dae, one child node per material colour), or the low-poly collision STLs
with ``low_poly=True``; the tool's rod and tip come from the model's own geoms. The environment
(the world body's geoms: table, wall, obstacle, floor) is drawn once under ``/env/<geom>``.

The URDF's ``<visual>/<collision>`` origins are baked into the vertices (the Panda's are all
identity); :func:`link_meshes` is what a test compares with MuJoCo's compiled collision meshes.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np
import trimesh
import viser

from cc_viz.model import robot
from cc_viz.model.scene import ROBOT_PREFIX, Scene
from cc_viz.viz import mesh_lod

log = logging.getLogger(__name__)

ROBOT_ROOT = "/robot"
ENV_ROOT = "/env"
# Colour of the low-poly collision meshes (they carry no material) [RGB 0-255].
LOW_POLY_RGB = (225, 228, 232)
# Initial camera [m, world frame]: in front of and to the right of the robot (which faces +x),
# looking at the workspace above the table; frames the whole arm and table at 4:3 and wider.
CAMERA_POSITION = (1.8, -1.3, 1.0)
CAMERA_LOOK_AT = (0.4, 0.0, 0.25)
CAMERA_FOV_DEG = 50.0
# Planes with size 0 (infinite in MuJoCo) are drawn with this half-extent [m].
_INFINITE_PLANE_HALF_M = 5.0
_PLANE_THICKNESS_M = 0.004


@dataclass(frozen=True)
class MeshPart:
    """One single-colour piece of a link's mesh, in the link (body) frame.

    Attributes:
        vertices: (V, 3) float32 [m].
        faces: (F, 3) uint32 vertex indices.
        rgb: colour, 0-255.
        opacity: 0-1 (1 = opaque).
    """

    vertices: np.ndarray
    faces: np.ndarray
    rgb: tuple[int, int, int]
    opacity: float = 1.0


def _rpy_to_matrix(rpy: np.ndarray) -> np.ndarray:
    """URDF roll-pitch-yaw (fixed axes x, y, z) -> rotation matrix R = Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    return np.array([
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ])


@functools.cache
def _urdf_origins(kind: str) -> dict[str, list[np.ndarray]]:
    """Link name -> 4x4 origins of its <visual> (or <collision>) elements that hold a mesh."""
    root = ET.fromstring(robot.panda_description().urdf)
    out: dict[str, list[np.ndarray]] = {}
    for link in root.iter("link"):
        for el in link.findall(kind):
            if el.find("geometry/mesh") is None:
                continue
            T = np.eye(4)
            origin = el.find("origin")
            if origin is not None:
                T[:3, :3] = _rpy_to_matrix(np.array([float(v) for v in origin.get("rpy", "0 0 0").split()]))
                T[:3, 3] = [float(v) for v in origin.get("xyz", "0 0 0").split()]
            out.setdefault(link.get("name"), []).append(T)
    return out


def _to_rgb_opacity(rgba) -> tuple[tuple[int, int, int], float]:
    rgba = np.asarray(rgba, dtype=float).ravel()
    if rgba.max() > 1.0:  # 0-255 colours (trimesh materials)
        rgba = rgba / 255.0
    rgb = tuple(int(round(255 * c)) for c in np.clip(rgba[:3], 0.0, 1.0))
    return rgb, float(rgba[3]) if rgba.size > 3 else 1.0


@functools.cache
def link_meshes(link: str, low_poly: bool = False) -> tuple[MeshPart, ...]:
    """A Panda link's meshes in its body frame, URDF origin applied, one part per colour.

    Args:
        link: URDF link name, e.g. "panda_link3" or "panda_hand".
        low_poly: the collision STLs (one light-grey part) instead of the visual .dae meshes.

    Returns:
        The parts; empty if the URDF gives the link no mesh.
    """
    kind = "collision" if low_poly else "visual"
    origins = _urdf_origins(kind).get(link, [])
    if not origins:
        return ()
    if len(origins) > 1:
        log.info("%s has %d %s elements; drawing the first", link, len(origins), kind)
    T = origins[0]
    path = robot.panda_description().mesh_path(link, kind)
    groups: dict[tuple, list[trimesh.Trimesh]] = {}
    if low_poly:
        groups[(LOW_POLY_RGB, 1.0)] = [trimesh.load(path, force="mesh")]
    else:
        loaded = trimesh.load(path)
        meshes = loaded.dump() if isinstance(loaded, trimesh.Scene) else [loaded]
        for m in meshes:
            visual = m.visual
            if hasattr(visual, "material") and visual.material is not None:
                color = visual.material.main_color
            else:
                color = visual.main_color
            groups.setdefault(_to_rgb_opacity(color), []).append(m)
    parts = []
    for (rgb, opacity), ms in groups.items():
        m = trimesh.util.concatenate(ms) if len(ms) > 1 else ms[0]
        v = m.vertices @ T[:3, :3].T + T[:3, 3]
        parts.append(MeshPart(v.astype(np.float32), np.asarray(m.faces, dtype=np.uint32), rgb, opacity))
    return tuple(parts)


@functools.cache
def simplified_link_meshes(link: str, low_poly: bool, cell_m: float) -> tuple[MeshPart, ...]:
    """:func:`link_meshes`, each part simplified on a ``cell_m`` grid (:func:`mesh_lod.cluster`; recordings)."""
    return tuple(dataclasses.replace(p, vertices=v, faces=f) for p in link_meshes(link, low_poly)
                 for v, f in [mesh_lod.cluster(p.vertices, p.faces, cell_m)] if len(f))


def geom_trimesh(model: mujoco.MjModel, geom: int) -> trimesh.Trimesh | None:
    """A MuJoCo geom's shape in its own geom frame, or None for a type that is not drawn.

    Boxes, spheres, capsules, cylinders and ellipsoids from ``geom_size``; planes as a thin box
    whose top face is the plane; meshes from the compiled ``mesh_vert`` / ``mesh_face``.
    """
    t = int(model.geom_type[geom])
    s = model.geom_size[geom]
    G = mujoco.mjtGeom
    if t == G.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * s)
    if t == G.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=3, radius=s[0])
    if t == G.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * s[1], radius=s[0], count=[24, 24])
    if t == G.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=s[0], height=2 * s[1], sections=32)
    if t == G.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=3, radius=1.0)
        m.apply_scale(s[:3])
        return m
    if t == G.mjGEOM_PLANE:
        hx = s[0] if s[0] > 0 else _INFINITE_PLANE_HALF_M
        hy = s[1] if s[1] > 0 else _INFINITE_PLANE_HALF_M
        m = trimesh.creation.box(extents=(2 * hx, 2 * hy, _PLANE_THICKNESS_M))
        m.apply_translation((0.0, 0.0, -_PLANE_THICKNESS_M / 2))
        return m
    if t == G.mjGEOM_MESH:
        mid = int(model.geom_dataid[geom])
        va, vn = int(model.mesh_vertadr[mid]), int(model.mesh_vertnum[mid])
        fa, fn = int(model.mesh_faceadr[mid]), int(model.mesh_facenum[mid])
        return trimesh.Trimesh(model.mesh_vert[va:va + vn].copy(), model.mesh_face[fa:fa + fn].copy(), process=False)
    return None


def _geom_label(model: mujoco.MjModel, geom: int) -> str:
    name = model.geom(geom).name
    if name.startswith(ROBOT_PREFIX):
        name = name[len(ROBOT_PREFIX):]
    return (name or f"geom{geom}").replace("/", "_")


def set_default_camera(server: viser.ViserServer) -> None:
    """Initial (and "Reset View") camera: front-right of the robot, looking at the workspace."""
    server.scene.set_up_direction("+z")
    server.initial_camera.position = CAMERA_POSITION
    server.initial_camera.look_at = CAMERA_LOOK_AT
    server.initial_camera.fov = np.deg2rad(CAMERA_FOV_DEG)


class SceneView:
    """The robot and environment of one compiled scene, as viser scene nodes.

    Args:
        server: the viser server to draw into.
        scene: the compiled scene (robot bodies are named ``robot/...``).
        low_poly: draw the collision STLs (fast in software rendering) instead of the visual meshes.
        set_camera: also set the server's initial camera (see :func:`set_default_camera`).
        collision_overlay: also draw every robot geom of the compiled model, translucent red, to
            check that the meshes line up with what MuJoCo simulates (debugging aid).
        simplify_m: draw the meshes simplified on a grid of this size [m] (:mod:`mesh_lod`; recordings).

    Attributes:
        body_nodes: robot body name (e.g. "robot/panda_link3") -> frame handle ``/robot/<link>``.
        env_nodes: environment geom name (``geom<i>`` if unnamed) -> mesh handle ``/env/<name>``.
        body_ids: (B,) body ids, in the order of ``body_nodes``.
    """

    def __init__(self, server: viser.ViserServer, scene: Scene, low_poly: bool = False, *,
                 set_camera: bool = True, collision_overlay: bool = False, simplify_m: float | None = None) -> None:
        self.server = server
        self.scene = scene
        self.low_poly = low_poly
        model = scene.model
        if set_camera:
            set_default_camera(server)
        api = server.scene

        self.env_nodes: dict[str, viser.SceneNodeHandle] = {}
        for g in range(model.ngeom):
            if model.geom_bodyid[g] != 0:
                continue
            label = model.geom(g).name or f"geom{g}"
            handle = self._add_geom(f"{ENV_ROOT}/{_geom_label(model, g)}", model, g)
            if handle is not None:
                self.env_nodes[label] = handle

        self.body_nodes: dict[str, viser.SceneNodeHandle] = {}
        self.link_nodes: dict[str, list] = {}   # link (e.g. "panda_hand", "tool") -> its mesh handles
        ids = []
        with server.atomic():
            for b in range(1, model.nbody):
                body_name = model.body(b).name
                if not body_name.startswith(ROBOT_PREFIX):
                    continue
                link = body_name[len(ROBOT_PREFIX):]
                node = f"{ROBOT_ROOT}/{link}"
                frame = api.add_frame(node, show_axes=False)
                self.body_nodes[body_name] = frame
                ids.append(b)
                parts = link_meshes(link, low_poly) if simplify_m is None else simplified_link_meshes(link, low_poly, simplify_m)
                meshes = self.link_nodes.setdefault(link, [])
                for k, part in enumerate(parts):
                    meshes.append(api.add_mesh_simple(f"{node}/mesh_{k}", part.vertices, part.faces, color=part.rgb,
                                                      opacity=None if part.opacity >= 1.0 else part.opacity))
                geoms = range(model.body_geomadr[b], model.body_geomadr[b] + model.body_geomnum[b])
                if not parts:  # no URDF mesh (the tool): draw the model's own geoms
                    for g in geoms:
                        h = self._add_geom(f"{node}/{_geom_label(model, g)}", model, g)
                        if h is not None:
                            meshes.append(h)
                if collision_overlay:
                    for g in geoms:
                        self._add_geom(f"{node}/collision_{g}", model, g, rgba=(1.0, 0.1, 0.1, 0.35))
        self.body_ids = np.array(ids, dtype=int)
        self._frames = list(self.body_nodes.values())
        # Bodies welded to the world (the base link) are posed once, here; update() skips them.
        self._moving = [(f, int(b)) for f, b in zip(self._frames, ids) if model.body_weldid[b] != 0]
        data = scene.make_data()  # the ready pose until the caller's first update
        with server.atomic():
            for frame, b in zip(self._frames, ids):
                frame.position, frame.wxyz = data.xpos[b], data.xquat[b]

    def _add_geom(self, name: str, model: mujoco.MjModel, g: int, rgba=None) -> viser.SceneNodeHandle | None:
        """Draw geom g at its pose relative to its body (world pose for the world body)."""
        mesh = geom_trimesh(model, g)
        if mesh is None:
            log.info("geom %s: type %s is not drawn", _geom_label(model, g),
                     mujoco.mjtGeom(int(model.geom_type[g])).name)
            return None
        rgb, opacity = _to_rgb_opacity(model.geom_rgba[g] if rgba is None else rgba)
        t = int(model.geom_type[g])
        flat = t in (mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_PLANE)
        return self.server.scene.add_mesh_simple(
            name, np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32),
            color=rgb, opacity=None if opacity >= 1.0 else opacity, flat_shading=flat,
            position=model.geom_pos[g].copy(), wxyz=model.geom_quat[g].copy(),
            cast_shadow=t != mujoco.mjtGeom.mjGEOM_PLANE,
        )

    def update(self, data: mujoco.MjData) -> None:
        """Pose the robot body nodes from ``data.xpos`` / ``data.xquat`` (world frame, wxyz).

        Bodies welded to the world (the base) were posed at construction and are skipped.

        Call after ``mj_forward``/``mj_step``. Runs inside ``server.atomic()``; viser ignores
        nested atomic blocks in the same thread, so a caller may wrap this together with other
        updates of the same frame in its own ``with server.atomic():``. Unchanged poses send
        nothing.
        """
        xpos, xquat = data.xpos, data.xquat
        with self.server.atomic():
            for frame, b in self._moving:
                frame.position = xpos[b]
                frame.wxyz = xquat[b]

    def update_env(self, scene: Scene) -> None:
        """Place the environment's nodes where ``scene`` (recompiled after a move) has its geoms."""
        model = scene.model
        for g in range(model.ngeom):
            label = model.geom(g).name or f"geom{g}"
            if model.geom_bodyid[g] == 0 and label in self.env_nodes:
                self.env_nodes[label].position = model.geom_pos[g].copy()
        self.scene = scene

    def set_see_through(self, links, opacity: float) -> None:
        """Make these links' meshes see-through (opacity < 1), e.g. so force arrows running inside
        the tool and hand stay visible; opacity 1: as drawn (the URDF's opacities)."""
        for link in links:
            for h in self.link_nodes.get(link, ()):
                h.opacity = None if opacity >= 1.0 else float(opacity)

    @property
    def robot_visible(self) -> bool:
        return all(f.visible for f in self._frames)

    @robot_visible.setter
    def robot_visible(self, visible: bool) -> None:
        for f in self._frames:
            f.visible = visible

    def remove(self) -> None:
        """Remove all the nodes this view added (e.g. before showing another scene)."""
        with self.server.atomic():
            for h in list(self.body_nodes.values()) + list(self.env_nodes.values()):
                h.remove()
        self.body_nodes.clear()
        self.env_nodes.clear()
        self._frames, self._moving = [], []
        self.body_ids = np.zeros(0, dtype=int)
