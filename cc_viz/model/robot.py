"""The Franka Panda: one 7-DoF URDF -> Pinocchio model + MuJoCo arm spec.

The description (URDF, meshes) ships in the package, ``cc_viz/model_data/panda`` (copied from
example-robot-data's panda_description, Apache-2.0: see its NOTICE), so the 400 MB
example-robot-data need not be installed. Its ``package://example-robot-data/...`` mesh URIs
resolve to that folder.

Both engines load the same URDF string (fingers removed), so their kinematics and dynamics agree by
construction. The MuJoCo side adds what a URDF cannot say: torque motors, a massless tool carrying
the wrist force/torque sensor, a compliant tool tip, and the end-effector site.

Frames: the end-effector is Pinocchio's ``panda_hand_tcp`` frame and MuJoCo's ``ee`` site (the tool
tip's centre). Quaternions here are wxyz (MuJoCo order).
"""

from __future__ import annotations

import functools
import pathlib
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import mujoco
import numpy as np

JOINT_NAMES = tuple(f"panda_joint{i}" for i in range(1, 8))
LINK_NAMES = ("panda_link0",) + tuple(f"panda_link{i}" for i in range(1, 8)) + ("panda_hand",)
# Franka's published joint torque limits [Nm].
TORQUE_LIMITS_NM = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
# The "ready" pose: tool pointing straight down in front of the robot [rad].
Q_READY = np.array([0.0, -0.785398, 0.0, -2.356194, 0.0, 1.570796, 0.785398])
EE_FRAME = "panda_hand_tcp"
EE_SITE = "ee"
FT_SITE = "ft"
FT_FORCE_SENSOR = "ft_force"
FT_TORQUE_SENSOR = "ft_torque"
TOOL_BODY = "tool"
TIP_GEOM = "tool_tip"
TIP_RADIUS_M = 0.015
# Tool-tip contact softness, chosen so impact force vs approach speed lands near the real Panda's
# (paper: ~10 N at 0.047 m/s, ~18 N at 0.11 m/s). The softness comes from the impedance ramp
# (solimp: soft at first touch, stiff after 10 mm) and a 30 ms time constant, not a long one:
# with solref 0.2 s MuJoCo lets a sliding tip creep up out of its contact and lose it.
TIP_SOLREF = (0.03, 1.0)
# Friction is softer (100 ms): with the normal's 30 ms the sliding tip chatters, losing contact
# for a few ms at a time above ~0.1 m/s; this leaves the impact force per m/s unchanged.
TIP_SOLREF_FRICTION = (0.1, 1.0)
TIP_SOLIMP = (0.3, 0.99, 0.01, 0.5, 1.0)
TIP_FRICTION = (0.3, 0.005, 0.0001)
_TCP_OFFSET_M = 0.1034  # panda_hand -> panda_hand_tcp along the hand's z axis
_PACKAGE_PREFIX = "package://example-robot-data/robots/panda_description/"  # the URDF's mesh URIs
PANDA_DIR = pathlib.Path(__file__).resolve().parents[1] / "model_data" / "panda"  # package data: what they name


@dataclass(frozen=True)
class PandaDescription:
    """The installed Panda description, reduced to the 7-DoF arm.

    Attributes:
        urdf: URDF XML of the arm and hand, finger links and joints removed.
        package_dir: the ``panda_description`` folder (:data:`PANDA_DIR`).
        collision_assets: ``package://`` mesh URI -> STL bytes, for MuJoCo's asset dict.
    """

    urdf: str
    package_dir: pathlib.Path

    def mesh_path(self, link: str, kind: str = "visual") -> pathlib.Path:
        """Path of a link's mesh file; kind is "visual" (.dae, high poly) or "collision" (.stl)."""
        if kind not in ("visual", "collision"):
            raise ValueError(f"mesh kind must be 'visual' or 'collision', got {kind!r}")
        stem = link.removeprefix("panda_")
        ext = "dae" if kind == "visual" else "stl"
        return self.package_dir / "meshes" / kind / f"{stem}.{ext}"

    @property
    def collision_assets(self) -> dict[str, bytes]:
        uris = set(re.findall(r'package://[^"]+\.stl', self.urdf))
        return {u: (self.package_dir / u.removeprefix(_PACKAGE_PREFIX)).read_bytes() for u in uris}


@functools.cache
def panda_description() -> PandaDescription:
    """Read the packaged Panda URDF and drop the two fingers (7-DoF arm + hand)."""
    package_dir = PANDA_DIR
    root = ET.parse(package_dir / "urdf" / "panda.urdf").getroot()
    for el in list(root):
        if "finger" in el.get("name", ""):
            root.remove(el)
    return PandaDescription(urdf=ET.tostring(root, encoding="unicode"), package_dir=package_dir)


def pinocchio_model():
    """Pinocchio model of the 7-DoF arm (fixed base), with frame ``panda_hand_tcp``."""
    import pinocchio as pin  # imported here so the math modules never pull it in

    model = pin.buildModelFromXML(panda_description().urdf)
    if model.nq != 7 or not model.existFrame(EE_FRAME):
        raise RuntimeError(f"unexpected Panda model: nq={model.nq}, has {EE_FRAME}: {model.existFrame(EE_FRAME)}")
    return model


def arm_spec() -> mujoco.MjSpec:
    """MuJoCo spec of the arm: motors, wrist F/T sensor, massless tool with a compliant tip.

    Robot geoms get contype=1, conaffinity=0: they collide with the environment (1/1) but never
    with each other. The base link and the hand never touch anything, so only the tool tip and
    the moving links can make contact.
    """
    desc = panda_description()
    spec = mujoco.MjSpec.from_string(desc.urdf, assets=desc.collision_assets)
    spec.compiler.fusestatic = False  # keep panda_hand as a body: the tool hangs from it
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = 1, 0
    for name in ("panda_link0", "panda_hand"):
        body = spec.body(name)
        if body is not None:
            for geom in body.geoms:
                geom.contype = 0
    for name, limit in zip(JOINT_NAMES, TORQUE_LIMITS_NM):
        act = spec.add_actuator(name=name, target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-limit, limit]

    # The tool: a massless body at the flange (the hand frame's origin), so the F/T sensor on it
    # reads exactly the tool's contact forces (no bias from tool weight).
    hand = spec.body("panda_hand")
    tool = hand.add_body(name=TOOL_BODY, mass=0.0, inertia=[0.0, 0.0, 0.0])
    tool.explicitinertial = True
    tool.add_site(name=FT_SITE, size=[0.01, 0.01, 0.01], rgba=[1, 0.5, 0, 0.5])
    tool.add_geom(
        name="tool_rod", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0.05, 0, 0, _TCP_OFFSET_M - 0.01],
        size=[0.008, 0, 0], contype=0, conaffinity=0, mass=0.0, rgba=[0.55, 0.4, 0.25, 1],
    )
    tool.add_geom(
        name=TIP_GEOM, type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[0, 0, _TCP_OFFSET_M], size=[TIP_RADIUS_M, 0, 0],
        # Collides only through the scene's explicit tip/environment pairs (scene._add_tip_pairs).
        contype=0, conaffinity=0, solref=list(TIP_SOLREF), friction=list(TIP_FRICTION),
        condim=3, mass=0.0, rgba=[0.8, 0.6, 0.3, 1],
    )
    tool.add_site(name=EE_SITE, pos=[0, 0, _TCP_OFFSET_M], size=[0.005, 0.005, 0.005], rgba=[1, 0, 0, 1])
    spec.add_sensor(name=FT_FORCE_SENSOR, type=mujoco.mjtSensor.mjSENS_FORCE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    spec.add_sensor(name=FT_TORQUE_SENSOR, type=mujoco.mjtSensor.mjSENS_TORQUE,
                    objtype=mujoco.mjtObj.mjOBJ_SITE, objname=FT_SITE)
    return spec
