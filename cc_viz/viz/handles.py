"""The handles a person drags in the 3-D scene: each contact's initial guess (the belief previewed
while dragging, the guess set on release) and the environment's surfaces (moved on release).

:class:`Handles` is a part of :class:`cc_viz.viz.app.App` (a base class); the attributes it uses
(``server``, ``session``, ``gizmos``, ``env_gizmos``, the locks, ...) are set up by ``App.__init__``.
Each handle carries a label (``gizmo_labels``: "guess <contact>" -> its label, "move <geom>" -> its).
"""

from __future__ import annotations

import mujoco
import numpy as np
import viser

from cc_viz.app.commands import Refused
from cc_viz.app.views import Snapshot
from cc_viz.belief import region
from cc_viz.task.limits import WORKSPACE_BOX_M
from cc_viz.viz import gui as gui_mod

GUESS_GIZMO_SCALE = 0.08
ENV_GIZMO_SCALE = 0.15   # larger than a guess's, so the two handles of a surface stay apart


def env_handle_offset(model, geom: int) -> np.ndarray:
    """Where a geom's move handle sits relative to its centre [m]: on a box's top, near its corner
    towards the default camera, away from the tool, the guesses' handles and the robot."""
    if int(model.geom_type[geom]) == mujoco.mjtGeom.mjGEOM_BOX:  # geom_size: half sizes
        sx, sy, sz = model.geom_size[geom]
        return np.array([0.8 * sx, -0.8 * sy, sz])
    return np.zeros(3)


class Handles:
    """App's drag handles (see the module docstring)."""

    def _add_guess_handles(self, snap: Snapshot) -> None:
        """One handle per contact at its initial guess (the old ones were removed by the rebuild)."""
        self.gizmos = {}
        self.gizmo_labels = {k: v for k, v in getattr(self, "gizmo_labels", {}).items() if k.startswith("move ")}
        for contact in snap.task.contacts:
            g = self._add_handle(f"/guess/{contact.name}", GUESS_GIZMO_SCALE, contact.guess_m, 0.9,
                                 translation_limits=WORKSPACE_BOX_M)
            self.gizmos[contact.name] = g
            self.gizmo_labels[f"guess {contact.name}"] = self._label(f"/guess/{contact.name}", f"guess {contact.name}",
                                                                     GUESS_GIZMO_SCALE)
            self._wire_gizmo(contact.name, g)

    def _add_env_handles(self, snap: Snapshot) -> None:
        """One move handle per surface the task's contacts name, replacing the previous task's."""
        for h in self.env_gizmos.values():
            h.remove()
        self.env_gizmos = {}
        self.gizmo_labels = {k: v for k, v in getattr(self, "gizmo_labels", {}).items() if not k.startswith("move ")}
        self._env_offset = {g: env_handle_offset(snap.scene.model, snap.scene.env_geoms[g]) for g in snap.task.required_geoms}
        for geom in snap.task.required_geoms:
            g = self._add_handle(f"/move/{geom}", ENV_GIZMO_SCALE, snap.geom_positions[geom] + self._env_offset[geom], 0.6)
            self.env_gizmos[geom] = g
            self.gizmo_labels[f"move {geom}"] = self._label(f"/move/{geom}", f"move {geom}", ENV_GIZMO_SCALE)
            self._wire_env_gizmo(geom, g)

    def _label(self, node: str, text: str, scale: float) -> viser.LabelHandle:
        """The handle's name, just above its z arrow (a child: it moves with the handle)."""
        return self.server.scene.add_label(f"{node}/label", text, position=(0.0, 0.0, 1.15 * scale),
                                           anchor="bottom-center", font_screen_scale=0.8)

    def _add_handle(self, node: str, scale: float, position, opacity: float, **limits) -> viser.TransformControlsHandle:
        """A translate-only handle drawn over everything (it must stay grabbable inside a surface)."""
        return self.server.scene.add_transform_controls(node, scale=scale, disable_rotations=True, position=position,
                                                        depth_test=False, opacity=opacity, **limits)

    # ------------------------------------------------------------------ moving the environment
    def _wire_env_gizmo(self, geom: str, g: viser.TransformControlsHandle) -> None:
        @g.on_update
        async def _(event) -> None:
            if event.phase != "end":
                self._env_dragging.add(geom)
                return
            self._env_dragging.discard(geom)
            if event.client is None:
                return
            offset = self._env_offset[geom]
            if gui_mod.act(event, self.session.move_geom, geom, np.asarray(g.position, dtype=float) - offset,
                           control=f"{geom}: move handle") is None:
                g.position = self.session.snapshot().geom_positions[geom] + offset   # refused: back

    def _sync_env_handles(self, snap: Snapshot) -> None:
        for geom, g in self.env_gizmos.items():
            if geom not in self._env_dragging and geom in snap.geom_positions:
                g.position = snap.geom_positions[geom] + self._env_offset[geom]
        self._on_event_loop(gui_mod.sync_environment, self.controls, snap)

    # ------------------------------------------------------------------ dragging a guess
    def _wire_gizmo(self, name: str, g: viser.TransformControlsHandle) -> None:
        @g.on_update
        async def _(event) -> None:
            pos = np.asarray(g.position, dtype=float)
            if event.phase != "end":
                with self._drag_lock:
                    self._dragging[name] = pos
                self._preview()
                return
            with self._drag_lock:
                self._dragging.pop(name, None)
            if event.client is None:
                return
            msg = gui_mod.act(event, self.session.set_contact, name, guess_m=pos, control=f"{name}: guess handle")
            if msg is None:  # refused: back to the accepted guess and its belief
                g.position = self.session.accepted_task.contact(name).guess_m
                self._shown.pop("params", None)

    def _preview(self) -> None:
        """While dragging: the ellipsoid, regions and p_c as releasing here would make them."""
        snap = self.session.snapshot()
        try:
            with self.server.atomic():
                self._draw_params(snap)
        except Refused:
            pass

    def _beliefs_for_display(self, snap: Snapshot) -> dict[str, region.Belief]:
        beliefs = dict(snap.beliefs)
        with self._drag_lock:
            dragging = dict(self._dragging)
        for name, guess in dragging.items():
            try:
                beliefs[name] = self.session.preview_belief(name, guess)
            except (Refused, KeyError):
                pass
        return beliefs
