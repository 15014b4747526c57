"""What one page shows of the scene: the force arrows (shared toggles, like every control; the tool
drawn see-through while any is shown), the contact normals (a shared toggle) and the camera
presets, "follow the tool" included (per page).

:class:`PageView` is a part of :class:`cc_viz.viz.app.App` (a base class); the attributes it uses
(``server``, ``session``, ``controls``, ``forces``, ``normals``, ``view``, ``_following``) are set up by
``App.__init__``.
"""

from __future__ import annotations

import numpy as np

from cc_viz.viz import gui as gui_mod

#: While force arrows are shown these links are drawn see-through: at a tip contact the arrows run
#: up the tool into the hand (MuJoCo's simulate makes the robot transparent for the same reason).
SEE_THROUGH_LINKS = ("tool", "panda_hand")
SEE_THROUGH_OPACITY = 0.3


class PageView:
    """App's force toggles and cameras (see the module docstring)."""

    def _wire_view(self, v: gui_mod.ViewControls) -> None:
        """Force toggles (shared, like every control) and camera presets (per page)."""
        def show() -> None:
            self.forces.show_wrist = bool(v.wrist_force.value)
            self.forces.show_contacts = bool(v.contact_forces.value)
            self._tool_opacity()

        for box in (v.wrist_force, v.contact_forces):
            @box.on_update
            async def _(event) -> None:
                show()

        @v.normals.on_update
        async def _(event) -> None:
            self._show_normals()

        @v.commands["Force arrows"].on_trigger
        async def _(event) -> None:
            on = not (v.wrist_force.value or v.contact_forces.value)
            v.wrist_force.value = v.contact_forces.value = on
            show()

        for name, button in v.cameras.items():
            key = {"follow": "Camera: follow the tool"}.get(name, f"Camera: {name}")
            for handle in (button, v.commands[key]):
                register = handle.on_click if hasattr(handle, "on_click") else handle.on_trigger

                @register
                async def _(event, name=name) -> None:
                    if event.client is not None:
                        self.set_camera(event.client, name)

        @self.server.on_client_disconnect
        def _(client) -> None:
            self._following.pop(client.client_id, None)
            self.controls.upload.forget(client.client_id)

    def _show_normals(self) -> None:
        """The contact normals shown or hidden as the View tab's "Contact normals" says."""
        on = bool(self.controls.view.normals.value)
        for overlay in self.normals.values():
            overlay.visible = on
        self._tool_opacity()

    def _tool_opacity(self) -> None:
        """Arrows along the tool would hide inside it and the hand: see-through while any force
        arrow is shown, or the normal of a contact the tool is on (made, not broken: it runs up the
        tool from the contact point)."""
        if self.view is not None:
            held = bool(self.controls.view.normals.value) and self._normal_in_tool
            shown = self.forces.show_wrist or self.forces.show_contacts or held
            self.view.set_see_through(SEE_THROUGH_LINKS, SEE_THROUGH_OPACITY if shown else 1.0)

    def set_camera(self, client, preset: str) -> None:
        """Put one page's camera at a preset of :data:`gui.CAMERA_PRESETS`; "follow" keeps
        moving it with the tool (each frame, by the tool's displacement, so the person can orbit)."""
        offset, look_at = gui_mod.CAMERA_PRESETS[preset]
        self._following.pop(client.client_id, None)
        if look_at is None:
            look_at = self.session.snapshot().ee_position_m
            self._following[client.client_id] = np.array(look_at, dtype=float)
        look_at = np.asarray(look_at, dtype=float)
        with client.atomic():  # viser moves look_at along with position: position first
            client.camera.up_direction = (0.0, 0.0, 1.0)
            client.camera.position = look_at + offset
            client.camera.look_at = look_at

    def _follow(self, ee: np.ndarray) -> None:
        if not self._following:
            return
        clients = self.server.get_clients()
        for cid, last in list(self._following.items()):
            client = clients.get(cid)
            delta = ee - last
            if client is None or not np.any(np.abs(delta) > 1e-4):
                continue
            cam = client.camera
            look_at = np.asarray(cam.look_at) + delta
            with client.atomic():
                cam.position = np.asarray(cam.position) + delta
                cam.look_at = look_at
            self._following[cid] = ee.copy()
