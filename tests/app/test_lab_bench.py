"""Issue 16 in-process: force arrows and contact markers, keyboard commands, camera presets, and
the F_d line of the "This trial" force chart after a target-force edit."""

import math

import numpy as np
import pytest
import viser

from cc_viz.batch import args as cli_args
from cc_viz.viz import app as app_mod, gui as gui_mod, page_view

from test_app import WAIT_S, FakeClient, on_viser_loop, person_clicks, person_sets  # noqa: E402 - same directory


@pytest.fixture
def app():
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    yield a
    a.stop()


def press(app, label, client):
    """What viser does when a page's hotkey fires the command ``label``."""
    handle = app.controls.view.commands[label]
    for cb in handle._impl.trigger_cb:
        on_viser_loop(handle, lambda cb=cb: cb(viser.CommandEvent(client, client.client_id, handle)))


def test_the_force_line_shows_the_edited_target_after_the_next_trial(app):
    client = FakeClient()
    old = app.session.accepted_task.contact("table").target_force_n
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_idle(WAIT_S)
    assert app.session.wait_until(lambda s: app.trial_plots.force.data[0][-1] > 1.0, WAIT_S)
    assert np.all(app.trial_plots.force.data[2] == old)
    person_sets(app.controls.contacts["table"].force, old + 4.0, client)
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_idle(WAIT_S) and len(app.session.snapshot().rows) == 2
    assert app.session.experiment.trials[-1].contacts[0].target_force_n == old + 4.0
    assert app.session.wait_until(lambda s: app._shown.get("trial_plot", (0,))[0] == 2, WAIT_S)
    np.testing.assert_array_equal(app.trial_plots.force.data[2], old + 4.0)   # was: the old target


def test_contact_forces_are_in_the_snapshot_and_drawn_when_toggled(app):
    s = app.session
    client = FakeClient()
    assert s.snapshot().contacts == () and np.linalg.norm(s.snapshot().wrist_force_n) < 1e-6  # free in the air
    person_sets(app.controls.view.wrist_force, True, client)
    person_sets(app.controls.view.contact_forces, True, client)
    s.set_speed(1.0)
    person_clicks(app.controls.run_one, client)
    assert s.wait_until(lambda snap: any(c.geom == "table" for c in snap.contacts)
                        and np.linalg.norm(snap.wrist_force_n) > 3.0, WAIT_S)
    s.pause(True)
    assert s.wait_until(lambda snap: snap.paused, WAIT_S)
    snap = s.snapshot()
    table = [c for c in snap.contacts if c.geom == "table"]
    # The solver's contact forces on the tip add up to what the wrist sensor measures (massless tool).
    total = np.sum([c.force_n for c in snap.contacts], axis=0)
    np.testing.assert_allclose(total, snap.wrist_force_n, atol=0.05 * np.linalg.norm(snap.wrist_force_n) + 0.05)
    assert total[2] > 0                                      # the table pushes the tool up
    for c in table:                                          # the point is on the table top, under the tip
        assert abs(c.position_m[2]) < 3e-3 and np.linalg.norm(c.position_m[:2] - snap.ee_position_m[:2]) < 5e-3
    f = app.forces
    points = np.array([c.position_m for c in snap.contacts])
    # viser keeps point clouds as float16: ~2e-4 m steps at 0.45 m
    assert s.wait_until(lambda _: f.contact_points.visible and f.wrist.visible and f.contact_points.points.shape
                        == points.shape and np.allclose(f.contact_points.points, points, atol=5e-4)
                        and np.allclose(f.wrist.points[0, 0], snap.ee_position_m, atol=1e-6), WAIT_S)
    np.testing.assert_allclose(f.wrist.points[0, 1] - f.wrist.points[0, 0], 0.005 * snap.wrist_force_n, atol=1e-5)
    tool = [h for link in page_view.SEE_THROUGH_LINKS for h in app.view.link_nodes[link]]
    assert len(tool) == 3 and all(h.opacity == page_view.SEE_THROUGH_OPACITY for h in tool)   # rod, tip, hand
    person_sets(app.controls.view.wrist_force, False, client)          # toggled off: hidden
    person_sets(app.controls.view.contact_forces, False, client)
    assert s.wait_until(lambda _: not f.contact_points.visible and not f.wrist.visible
                        and not f.contact_forces.visible, WAIT_S)
    # the table's normal, drawn from the contact point, still runs up the tool: see-through for it
    assert app._normal_in_tool and all(h.opacity == page_view.SEE_THROUGH_OPACITY for h in tool)
    person_sets(app.controls.view.normals, False, client)             # normals hidden too
    assert all(h.opacity is None for h in tool)                                         # opaque again
    person_sets(app.controls.view.normals, True, client)
    press(app, "Force arrows", client)                                 # F: both back on
    assert app.controls.view.wrist_force.value and app.controls.view.contact_forces.value
    assert s.wait_until(lambda _: f.contact_forces.visible, WAIT_S)
    s.set_speed(math.inf)
    s.pause(False)
    assert s.wait_idle(WAIT_S)
    assert not client.notifications


def test_keyboard_commands_run_pause_step_and_reset(app):
    s = app.session
    client = FakeClient()
    assert {label: h.hotkey for label, h in app.controls.view.commands.items()} == {
        label: key for label, (key, _) in gui_mod.HOTKEYS.items()}
    for label in gui_mod.HOTKEYS:                     # the help panel lists every command
        assert label in app.controls.view.help.content
    s.set_speed(0.25)
    press(app, "Run / pause", client)                 # idle: runs one trial
    assert s.wait_until(lambda snap: snap.trial is not None, WAIT_S)
    press(app, "Run / pause", client)                 # running: pauses
    assert s.wait_until(lambda snap: snap.paused, WAIT_S)
    k = s.snapshot().trial.k
    press(app, "Step", client)
    assert s.wait_until(lambda snap: snap.trial.k == k + 25, WAIT_S)
    press(app, "Reset robot", client)
    assert s.wait_idle(WAIT_S) and s.snapshot().trial is None and s.snapshot().rows == ()
    press(app, "Run / pause", client)                 # paused and idle: runs (unpaused) to the end
    s.set_speed(math.inf)
    assert s.wait_until(lambda snap: len(snap.rows) == 1, WAIT_S)
    assert not client.notifications


class FakeCamera:
    """Like viser's CameraHandle: moving the position moves look_at by the same offset."""

    def __init__(self):
        self._position, self.look_at, self.up_direction = np.zeros(3), np.ones(3), (0.0, 0.0, 1.0)

    @property
    def position(self):
        return self._position

    @position.setter
    def position(self, p):
        self.look_at = np.asarray(self.look_at) + np.asarray(p) - self._position
        self._position = np.asarray(p, dtype=float)


class FakeCameraClient(FakeClient):
    client_id = 77

    def __init__(self):
        super().__init__()
        self.camera = FakeCamera()

    def atomic(self):
        import contextlib
        return contextlib.nullcontext()


def test_camera_presets_and_following_the_tool(app, monkeypatch):
    client = FakeCameraClient()
    for name, (offset, look_at) in gui_mod.CAMERA_PRESETS.items():
        if look_at is None:
            continue
        person_clicks(app.controls.view.cameras[name], client)
        np.testing.assert_allclose(client.camera.look_at, look_at)
        np.testing.assert_allclose(client.camera.position, np.add(look_at, offset))
    monkeypatch.setattr(app.server, "get_clients", lambda: {client.client_id: client})
    press(app, "Camera: follow the tool", client)
    ee0 = app.session.snapshot().ee_position_m
    np.testing.assert_allclose(client.camera.look_at, ee0)
    app.session.run(1)
    assert app.session.wait_idle(WAIT_S)
    ee1 = app.session.snapshot().ee_position_m
    assert np.linalg.norm(ee1 - ee0) > 0.05
    # followed to within the 0.1 mm the view ignores (a camera message per frame for a creeping tool is noise)
    assert app.session.wait_until(lambda _: np.allclose(client.camera.look_at, ee1, atol=1.5e-4), WAIT_S)
    np.testing.assert_allclose(client.camera.position - client.camera.look_at,
                               gui_mod.CAMERA_PRESETS["follow"][0], atol=1e-9)   # same view, moved along
    person_clicks(app.controls.view.cameras["top"], client)                     # another preset: stops following
    assert not app._following


def test_moving_the_table_from_the_page_is_met_next_trial_saved_and_resumed(tmp_path):
    from cc_viz.app.session import Session

    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True, out=tmp_path), speed=math.inf)
    try:
        s, client = a.session, FakeClient()
        person_clicks(a.controls.run_one, client)
        assert s.wait_idle(WAIT_S)
        z1 = s.experiment.trials[-1].contacts[0].true_position_m[2]
        old = s.snapshot().geom_positions["table"].copy()
        new = old + [0.0, 0.0, -0.02]
        for bad in ((0.0, float("nan"), 0.0), tuple(old + [0.0, 0.0, -0.9])):   # refused, nothing changes
            person_sets(a.controls.environment["table"], bad, client)
        assert [t for t, _ in client.notifications] == ["Move the environment: table refused"] * 2 and s.posted == 1
        person_sets(a.controls.environment["table"], tuple(new), client)
        assert s.wait_idle(WAIT_S)
        np.testing.assert_allclose(s.snapshot().geom_positions["table"], new)
        assert s.wait_until(lambda _: np.allclose(a.view.env_nodes["table"].position, new)         # redrawn
                            and np.allclose(a.env_gizmos["table"].position, new + a._env_offset["table"]), WAIT_S)
        person_clicks(a.controls.run_one, client)
        assert s.wait_idle(WAIT_S)
        t2 = s.experiment.trials[-1].contacts[0]
        assert t2.detected and t2.true_position_m[2] == pytest.approx(z1 - 0.02, abs=2e-3)  # met lower
        event = {"after_trial": 1, "geom": "table", "old_m": old.tolist(), "new_m": new.tolist()}
        assert s.experiment.summary()["user_moves"] == [event]
        save_dir = s.snapshot().save_dir
    finally:
        a.stop()
    resumed = Session(task=None, resume=save_dir)   # the saved state reproduces the moved world
    np.testing.assert_allclose(resumed.snapshot().geom_positions["table"], new)
    assert resumed.experiment.user_moves == [event]
