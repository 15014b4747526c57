"""Ground truth of a simulated scene: the true joint state, tool pose and contacts.

For judging (metrics, Table 2, benchmarks) and display only: the controller never reads it (it
sees the simulator's sensors, ``Simulator.measured_joint_angles`` / ``measured_force``, and the
compiled step's own noisy encoder reading). A trial given no ``Truth`` runs the same.
"""

from __future__ import annotations

import mujoco
import numpy as np


class Truth:
    """Reads a simulator's current state (after ``use_scene`` too: it follows ``sim.data``)."""

    def __init__(self, sim):
        self.sim = sim

    def joint_state(self) -> tuple[np.ndarray, np.ndarray]:
        """True joint angles [rad] and velocities [rad/s] (7,) each (copies)."""
        d, sc = self.sim.data, self.sim.scene
        return d.qpos[sc.qpos_adr].copy(), d.qvel[sc.dof_adr].copy()

    def ee_position(self) -> np.ndarray:
        """The tool's true position (its site) [m]."""
        return self.sim.data.site_xpos[self.sim.scene.ee_site].copy()

    def on_touch_plane(self, geom: str, point: np.ndarray, p: np.ndarray) -> np.ndarray:
        """p [m] moved along the normal of the face of ``geom`` that MuJoCo's contact ``point``
        is on, onto the plane the tip's centre is on when the rigid tip just touches that face
        (``Scene.touch_plane``); p as it is where there is no such plane."""
        plane = self.sim.scene.touch_plane(geom, np.zeros(3), at=point)
        if plane is None:
            return p
        n, d = plane
        return p - (n @ p - d) * n

    def tool_contacts(self) -> list[tuple[str, np.ndarray]]:
        """(environment geom name, contact point [m]) for every contact of the tool tip."""
        out, data, scene = [], self.sim.data, self.sim.scene
        tip, names = scene.tip_geom, scene.env_geom_names
        for i in range(data.ncon):
            c = data.contact[i]
            if c.geom1 == tip or c.geom2 == tip:
                other = c.geom2 if c.geom1 == tip else c.geom1
                out.append((names.get(int(other), f"geom{other}"), c.pos.copy()))
        return out

    def arm_contacts(self) -> list[tuple[str, str]]:
        """(robot body name, environment geom name) for every contact of a robot geom other than
        the tool tip with the environment, once per pair: the arm itself touching the world,
        which the wrist's F/T sensor does not feel."""
        model, out = self.sim.model, []
        for _, _, robot_geom, env, _ in self._robot_world_contacts():
            if robot_geom == self.sim.scene.tip_geom:
                continue
            pair = (model.body(int(model.geom_bodyid[robot_geom])).name.removeprefix("robot/"), env)
            if pair not in out:
                out.append(pair)
        return out

    def contact_forces(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(environment geom name, contact point [m], force on the robot [N], world frame) for every
        contact between a robot geom and the environment, as MuJoCo's solver reports it (the F/T
        sensor's ``external_force_world`` is their sum for the tip). Pure reads of the current
        step (no noise drawn, so a viewer calling it changes nothing)."""
        model, data, out = self.sim.model, self.sim.data, []
        f6 = np.zeros(6)
        for i, c, _, env, robot_is_geom2 in self._robot_world_contacts():
            mujoco.mj_contactForce(model, data, i, f6)
            # f6[:3] is in the contact frame (rows of c.frame; normal first) and acts on geom2.
            f_on_geom2 = c.frame.reshape(3, 3).T @ f6[:3]
            out.append((env, c.pos.copy(), f_on_geom2 if robot_is_geom2 else -f_on_geom2))
        return out

    def _robot_world_contacts(self):
        """(contact index, the contact, robot geom id, environment geom name, whether the robot's
        geom is the contact's geom2) for every contact between a robot geom and the world."""
        model, data = self.sim.model, self.sim.data
        for i in range(data.ncon):
            c = data.contact[i]
            world1, world2 = model.geom_bodyid[c.geom1] == 0, model.geom_bodyid[c.geom2] == 0
            if world1 == world2:  # robot-robot (none here) or world-world
                continue
            env, robot_geom = (int(c.geom1), int(c.geom2)) if world1 else (int(c.geom2), int(c.geom1))
            yield i, c, robot_geom, model.geom(env).name or f"geom{env}", bool(world1)
