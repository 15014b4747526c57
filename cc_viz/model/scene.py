"""A task's environment (cc_viz/scenes/*.xml) + the Panda arm -> one compiled MjModel.

The environment file holds only the world: named geoms (a ``table`` always, plus whatever the
task's contacts name) and optionally a ``robot_base`` frame where the arm is attached. Physics
options are set here, not in the file, so every scene runs with the same solver.
"""

from __future__ import annotations

import pathlib
from dataclasses import dataclass, field

import mujoco
import numpy as np

from cc_viz.model import mjlog, robot

SCENES_DIR = pathlib.Path(__file__).resolve().parents[1] / "scenes"  # package data: ships in the wheel
TIMESTEP_S = 0.001
REQUIRED_GEOMS = ("table",)
ROBOT_PREFIX = "robot/"  # every robot element's name in the compiled model starts with this

mjlog.ensure_routed()  # before any model is compiled: MuJoCo would log into the working directory


class SceneError(ValueError):
    """An environment file that cannot be used; the message names the file and the problem."""


@dataclass(frozen=True)
class Scene:
    """A compiled scene and the ids the rest of the code needs.

    Attributes:
        model: the compiled MuJoCo model (dt = 1 ms, implicitfast, elliptic cones, Newton).
        path: the environment file it came from.
        qpos_adr, dof_adr: addresses of the 7 arm joints in qpos / qvel.
        ee_site, ft_site: site ids of the end-effector (tool tip centre) and the F/T sensor.
        ft_force_adr, ft_torque_adr: sensordata addresses of the F/T sensor's force and torque.
        tip_geom: geom id of the tool tip.
        tool_body: body id of the (massless) tool.
        env_geoms: environment geom name -> geom id.
        spec: the MjSpec it was compiled from (kept so the world can be edited and recompiled,
            e.g. a task's scheduled moves; ids stay the same).
    """

    model: mujoco.MjModel
    path: pathlib.Path
    qpos_adr: np.ndarray
    dof_adr: np.ndarray
    ee_site: int
    ft_site: int
    ft_force_adr: int
    ft_torque_adr: int
    tip_geom: int
    tool_body: int
    env_geoms: dict[str, int]
    spec: mujoco.MjSpec | None = field(default=None, compare=False, repr=False)

    @property
    def env_geom_names(self) -> dict[int, str]:
        """Environment geom id -> name."""
        return {i: n for n, i in self.env_geoms.items()}

    def face_normal(self, geom: str, start: np.ndarray, end: np.ndarray) -> np.ndarray | None:
        """The unit outward normal of the face of environment geom ``geom`` that the tip centre
        moving from ``start`` to ``end`` meets: a box's face it enters first (an oblique approach
        to a table meets its top, whatever axis it moves most along), or if it never reaches the
        box, the face most against the motion; a plane's normal. World frame, from the
        environment file (a move translates a geom, never turns it); None for other shapes."""
        start = np.asarray(start, float)
        face = self._face(geom, np.asarray(end, float) - start, entry_from=start)
        return None if face is None else face[0]

    def touch_plane(self, geom: str, direction: np.ndarray, at=None) -> tuple[np.ndarray, float] | None:
        """(n, d): where the spherical tip's centre p is when the rigid tip just touches that face
        (or, given a point ``at`` on the geom's surface, the box face nearest it), n . p = d (the
        face's plane out by the tip's radius); None for other shapes or tips."""
        face = self._face(geom, direction, at)
        if face is None or self.model.geom_type[self.tip_geom] != mujoco.mjtGeom.mjGEOM_SPHERE:
            return None
        n, point = face
        return n, float(n @ point + self.model.geom_size[self.tip_geom][0])

    def _face(self, geom: str, direction: np.ndarray, at=None, entry_from=None) -> tuple[np.ndarray, np.ndarray] | None:
        """(outward unit normal, a point on it) of the face ``face_normal`` describes, or of the
        box face nearest the point ``at``."""
        if geom not in self.env_geoms:
            return None
        g = self.env_geoms[geom]
        data = mujoco.MjData(self.model)
        mujoco.mj_kinematics(self.model, data)
        R, centre = data.geom_xmat[g].reshape(3, 3), data.geom_xpos[g].copy()
        kind = self.model.geom_type[g]
        if kind == mujoco.mjtGeom.mjGEOM_PLANE:
            return R[:, 2].copy(), centre
        if kind != mujoco.mjtGeom.mjGEOM_BOX:
            return None
        faces = np.concatenate([R.T, -R.T])  # the six outward face normals, one per row
        half = np.tile(self.model.geom_size[g], 2)  # each face's distance from the centre
        direction = np.asarray(direction, float)
        if at is not None:
            i = int(np.argmin(np.abs(faces @ (np.asarray(at, float) - centre) - half)))
        else:
            reach = half + self.model.geom_size[self.tip_geom][0]  # where the tip centre touches
            i = None if entry_from is None else _entry_face(faces @ (entry_from - centre) - reach, faces @ direction)
            i = int(np.argmin(faces @ direction)) if i is None else i
        return faces[i].copy(), centre + faces[i] * half[i]

    def make_data(self, q: np.ndarray = robot.Q_READY) -> mujoco.MjData:
        """Fresh MjData with the arm at joint angles q [rad], at rest, kinematics computed."""
        data = mujoco.MjData(self.model)
        data.qpos[self.qpos_adr] = q
        mujoco.mj_forward(self.model, data)
        return data

    def external_force_world(self, data: mujoco.MjData) -> np.ndarray:
        """External force on the tool in world frame [N], from the wrist F/T sensor.

        The sensor reports the force the tool exerts on its parent, in the site frame; with a
        massless tool that is minus the contact force on the tool.
        """
        return sensor_force_world(*self.ft_views(data))

    def ft_views(self, data: mujoco.MjData) -> tuple[np.ndarray, np.ndarray]:
        """(the F/T site's orientation (3, 3), the sensor's force reading (3,)): views of data,
        which MuJoCo updates in place each step (a simulator keeps them)."""
        return data.site_xmat[self.ft_site].reshape(3, 3), data.sensordata[self.ft_force_adr:self.ft_force_adr + 3]


def _entry_face(gap: np.ndarray, along: np.ndarray) -> int | None:
    """The face through which a point p(s) = p0 + s d, s in [0, 1], first enters a convex box
    (the slab method), given per face its gap n . p0 - reach (> 0: outside that face) and its rate
    n . d; None if p0 is inside or the motion misses the box."""
    if np.all(gap <= 0.0) or np.any((along == 0.0) & (gap > 0.0)):
        return None
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -gap / along                  # where p crosses each face's plane
    enter, leave = along < 0.0, along > 0.0
    s_in = np.where(enter, s, -np.inf)
    i = int(np.argmax(s_in))
    s_out = np.min(np.where(leave, s, np.inf), initial=np.inf)
    return i if 0.0 <= s_in[i] <= min(1.0, s_out) else None


def sensor_force_world(R: np.ndarray, f_sensor: np.ndarray) -> np.ndarray:
    """``Scene.external_force_world`` from its ``ft_views``."""
    return R.dot(-f_sensor)  # .dot: less overhead than @


def resolve_env_path(env: str | pathlib.Path, relative_to: pathlib.Path | None = None) -> pathlib.Path:
    """An environment file name -> path: as given, else relative to a task file, else in cc_viz/scenes/."""
    path = pathlib.Path(env)
    candidates = [path]
    if relative_to is not None and not path.is_absolute():
        candidates.append(relative_to.parent / path)
    candidates.append(SCENES_DIR / path)
    for c in candidates:
        if c.is_file():
            return c
    raise SceneError(f"{env}: environment file not found (looked in {', '.join(str(c) for c in candidates)})")


MUJOCO_DEFAULT_SOLREF = (0.02, 1.0)  # a geom's solref when its file gives none


def _add_tip_pairs(spec: mujoco.MjSpec, env_geoms: list, path: pathlib.Path) -> None:
    """Explicit contact pairs between the tool tip and every colliding environment geom.

    The pair carries the surface's own sliding friction, so surfaces of different materials
    slide differently, and the tip's contact softness (robot.TIP_SOLREF / TIP_SOLIMP) unless the
    file gives the surface a solref of its own (anything but MuJoCo's default 0.02 1): a steel
    block (0.004 1) is stiffer than the tip, a rubber mat (0.06 1) softer.
    """
    tip = ROBOT_PREFIX + robot.TIP_GEOM
    for geom in env_geoms:
        if not (geom.contype or geom.conaffinity):
            continue
        if not geom.name:
            raise SceneError(f"{path}: every colliding geom needs a name (one has none)")
        mu = float(geom.friction[0])
        own = [float(v) for v in geom.solref]
        solref = own if own != list(MUJOCO_DEFAULT_SOLREF) else list(robot.TIP_SOLREF)
        spec.add_pair(name=f"tip_{geom.name}", geomname1=tip, geomname2=geom.name, condim=3,
                      friction=[mu, mu, robot.TIP_FRICTION[1], robot.TIP_FRICTION[2], robot.TIP_FRICTION[2]],
                      solref=solref, solreffriction=list(robot.TIP_SOLREF_FRICTION), solimp=list(robot.TIP_SOLIMP))


def load_scene(env: str | pathlib.Path, required_geoms: tuple[str, ...] = ()) -> Scene:
    """Compose an environment file and the Panda into a compiled scene.

    Args:
        env: path of an MJCF environment file (or a name in cc_viz/scenes/).
        required_geoms: geom names the task needs besides ``table`` (e.g. "wall").

    Raises:
        SceneError: the file is missing, does not parse, lacks a required geom, or the composed
            model does not compile. The message starts with the file's path.
    """
    path = resolve_env_path(env)
    spec = _env_spec(path, required_geoms)
    model = _with_robot(spec, path)
    return _scene_of(model, path, spec)


def _env_spec(path: pathlib.Path, required_geoms: tuple[str, ...]) -> mujoco.MjSpec:
    """The environment file parsed, checked for its required (and no reserved) geom names."""
    try:
        spec = mujoco.MjSpec.from_string(path.read_text())
    except (ValueError, mujoco.FatalError) as e:  # MuJoCo raises ValueError on parse errors
        raise SceneError(f"{path}: not a valid MJCF file: {e}") from e
    names = {g.name for g in spec.geoms}
    missing = [g for g in dict.fromkeys(REQUIRED_GEOMS + tuple(required_geoms)) if g not in names]
    if missing:
        raise SceneError(f"{path}: missing required geom(s) {missing}; the file has {sorted(n for n in names if n)}")
    if any(n.startswith(ROBOT_PREFIX) for n in names):
        raise SceneError(f"{path}: geom names starting with {ROBOT_PREFIX!r} are reserved for the robot")
    return spec


def _with_robot(spec: mujoco.MjSpec, path: pathlib.Path) -> mujoco.MjModel:
    """The simulation options set, the Panda attached (at ``robot_base`` if the file has that
    frame), the tip's contact pairs added, compiled."""
    spec.option.timestep = TIMESTEP_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.solver = mujoco.mjtSolver.mjSOL_NEWTON
    spec.compiler.fusestatic = False
    env_geoms = list(spec.geoms)
    arm = robot.arm_spec()
    base = spec.frame("robot_base") if "robot_base" in {f.name for f in spec.frames} else spec.worldbody.add_frame()
    spec.attach(arm, frame=base, prefix=ROBOT_PREFIX)
    _add_tip_pairs(spec, env_geoms, path)
    try:
        return spec.compile()
    except ValueError as e:
        raise SceneError(f"{path}: the scene does not compile with the robot: {e}") from e


def _scene_of(model: mujoco.MjModel, path: pathlib.Path, spec: mujoco.MjSpec) -> Scene:
    """The compiled model with the robot's joint, site and sensor addresses looked up once."""
    def robot_id(kind, name: str) -> int:
        return mujoco.mj_name2id(model, kind, ROBOT_PREFIX + name)

    joints = [robot_id(mujoco.mjtObj.mjOBJ_JOINT, n) for n in robot.JOINT_NAMES]
    env_geoms = {}
    for i in range(model.ngeom):
        if model.geom_bodyid[i] == 0 and model.geom(i).name:
            env_geoms[model.geom(i).name] = i
    sensor = mujoco.mjtObj.mjOBJ_SENSOR
    return Scene(
        model=model,
        path=path,
        qpos_adr=np.array([model.jnt_qposadr[j] for j in joints]),
        dof_adr=np.array([model.jnt_dofadr[j] for j in joints]),
        ee_site=robot_id(mujoco.mjtObj.mjOBJ_SITE, robot.EE_SITE),
        ft_site=robot_id(mujoco.mjtObj.mjOBJ_SITE, robot.FT_SITE),
        ft_force_adr=int(model.sensor_adr[robot_id(sensor, robot.FT_FORCE_SENSOR)]),
        ft_torque_adr=int(model.sensor_adr[robot_id(sensor, robot.FT_TORQUE_SENSOR)]),
        tip_geom=robot_id(mujoco.mjtObj.mjOBJ_GEOM, robot.TIP_GEOM),
        tool_body=robot_id(mujoco.mjtObj.mjOBJ_BODY, robot.TOOL_BODY),
        env_geoms=env_geoms,
        spec=spec,
    )
