"""Issue 16 in Chromium: force arrows toggled from the page appear in the scene (state and pixels),
and the keyboard shortcuts and camera presets work from a real key press."""

import io
import math
import os
import shutil
import time

import numpy as np
import pytest
from PIL import Image

from cc_viz.viz import gui as gui_mod, scene_view

import pages  # noqa: E402 - same directory (rootdir import)
from pages import open_page  # noqa: E402 - same directory (rootdir import)
from test_app_browser import ROOT, _save  # noqa: E402
from test_render import changed  # noqa: E402

TIMEOUT_S = pages.TIMEOUT_S   # one generous wait for every browser test (pages.py)


@pytest.fixture(scope="module")
def app():
    with pages.running_app("approach") as a:
        yield a


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, close_notices=True)
    yield pg
    pg.close()


def _client(app):
    return next(iter(app.server.get_clients().values()))


def _keys(page, *keys):
    """Key presses with the focus on the page itself (viser ignores hotkeys typed into a field)."""
    page.evaluate("document.activeElement && document.activeElement.blur()")
    for k in keys:
        page.keyboard.press(k)


def test_shortcuts_run_pause_step_reset_and_camera(page, app):
    s = app.session
    # A tenth of real time: the trial is still running when the second key press arrives, which on
    # a loaded machine took long enough at half speed for the trial to end (the press then ran a
    # second trial instead of pausing the first).
    s.set_speed(0.1)
    _keys(page, "Space")                                   # idle: runs one trial
    assert s.wait_until(lambda snap: snap.trial is not None and snap.trial.k > 100, TIMEOUT_S)
    _keys(page, "Space")                                   # pauses
    assert s.wait_until(lambda snap: snap.paused, TIMEOUT_S), (len(s.snapshot().rows), s.snapshot().trial)
    time.sleep(0.2)
    k = s.snapshot().trial.k
    _keys(page, "ArrowRight")
    assert s.wait_until(lambda snap: snap.trial.k == k + 25, TIMEOUT_S)
    _keys(page, "Backspace")                               # reset: the trial is dropped
    assert s.wait_until(lambda snap: snap.trial is None and snap.applied >= s.posted, TIMEOUT_S)
    assert s.snapshot().rows == ()
    offset, look_at = gui_mod.CAMERA_PRESETS["top"]
    _keys(page, "3")
    cam = _client(app).camera                              # the page reports its camera back
    assert s.wait_until(lambda _: np.allclose(cam.position, np.add(look_at, offset), atol=1e-3), TIMEOUT_S)
    page.get_by_role("tab", name="View").click()
    page.get_by_role("button", name="Camera: Side").click()
    offset, look_at = gui_mod.CAMERA_PRESETS["side"]
    assert s.wait_until(lambda _: np.allclose(cam.position, np.add(look_at, offset), atol=1e-3), TIMEOUT_S)
    for label in gui_mod.HOTKEYS:                          # the help table lists every shortcut
        page.locator("td", has_text=label).first.wait_for(timeout=TIMEOUT_S * 1000)
    page.get_by_role("tab", name="Run").click()
    page.get_by_role("button", name="Step").click()        # idle: a paused trial, 25 steps of it
    assert s.wait_until(lambda snap: snap.trial is not None and snap.trial.k == 25, TIMEOUT_S)
    n = len(s.applied_log)
    s.set_speed(math.inf)
    page.keyboard.press("Space")                           # the focus is on the Step button:
    assert s.wait_idle(TIMEOUT_S)                          # only the hotkey acts (resume), no click
    assert [a.kind for a in list(s.applied_log)[n:]] == ["speed", "pause"]
    assert s.snapshot().rows[-1].status == "ok"


def _changed_and_settled(page, app, ref: np.ndarray, min_px: int = 300) -> np.ndarray:
    """The canvas once it differs from ``ref`` in ``min_px`` pixels or more and two screenshots 1 s
    apart agree (software WebGL takes seconds per frame on a loaded machine)."""
    t0, nudges = time.monotonic(), 0
    pos = np.array(_client(app).camera.position)
    prev = pages.canvas(page)
    while time.monotonic() - t0 < TIMEOUT_S:
        time.sleep(1.0)
        now = pages.canvas(page)
        if changed(ref, now).sum() >= min_px and not changed(prev, now).any():
            return now
        if time.monotonic() - t0 > 20 * (nudges + 1) and changed(ref, now).sum() < min_px:
            # Not redrawn (or only a few pixels: 17 and 126 in two failed runs beside the suite):
            # under heavy load the client can miss a redraw of an unchanged view (never on a quiet
            # machine). Moving the camera by 0.1 mm makes it draw the scene as it now is, from
            # (to the pixel) the same viewpoint. Every 20 s to the other side:
            # viser merges unsent updates of one property, so a move and its return, merged under
            # load, were no move at all (seen in CI, and beside two CPU hogs: nothing in 240 s).
            nudges += 1
            _client(app).camera.position = pos + np.array([1e-4 * (-1) ** nudges, 0.0, 0.0])
        prev = now
    _save("force_arrows_ref.png", _png(ref))  # what the failure saw, for whoever reads the log
    _save("force_arrows_last.png", _png(prev))
    snap = app.session.snapshot()
    raise AssertionError(f"the canvas did not change in {min_px} pixels and settle in {TIMEOUT_S} s "
                         f"(last: {changed(ref, prev).sum()} pixels changed; nudges {nudges}; "
                         f"wrist {snap.wrist_force_n}, paused {snap.paused}, trial k "
                         f"{snap.trial.k if snap.trial else None})")


def _png(img: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(img).save(buf, format="PNG")
    return buf.getvalue()


def test_force_arrows_toggled_on_the_page(page, app):
    s = app.session
    page.get_by_role("tab", name="View").click()
    page.get_by_role("button", name="Camera: Follow the tool").click()   # close enough to see 5 cm arrows
    s.set_speed(1.0)
    s.run(1)                                               # (the last trial left the tool resting on the table)
    assert s.wait_until(lambda snap: snap.trial is not None and any(c.geom == "table" for c in snap.contacts)
                        and np.linalg.norm(snap.wrist_force_n) > 5.0, TIMEOUT_S)
    s.pause(True)
    assert s.wait_until(lambda snap: snap.paused, TIMEOUT_S)
    before, t0 = pages.canvas(page), time.monotonic()
    while time.monotonic() - t0 < TIMEOUT_S:  # the paused scene settles (camera, trace; seconds in software WebGL)
        time.sleep(1.0)
        now = pages.canvas(page)
        if changed(before, now).sum() == 0:
            break
        before = now
    page.get_by_label("Wrist force arrow").check()
    page.get_by_label("Contact forces and points").check()
    f = app.forces
    assert s.wait_until(lambda _: f.wrist.visible and f.contact_forces.visible and f.contact_points.visible,
                        TIMEOUT_S)
    page.mouse.move(5, 715)  # no tooltip over the toggles in the picture
    shown = _changed_and_settled(page, app, before)
    path = _save("app_forces.png", page.screenshot())
    if os.environ.get("CC_VIZ_SAVE_SCREENSHOT") == "1":  # the README's picture
        shutil.copy(path, ROOT / "static" / "app_forces.png")
    page.get_by_label("Wrist force arrow").uncheck()
    page.get_by_label("Contact forces and points").uncheck()
    assert s.wait_until(lambda _: not (f.wrist.visible or f.contact_forces.visible or f.contact_points.visible),
                        TIMEOUT_S)
    page.mouse.move(5, 715)  # where it was when ``shown`` was taken
    # Compared with the same paused scene without them: ``before`` may still be a frame from
    # before the pause on a loaded machine, while both of these were drawn after the arrows came.
    hidden = _changed_and_settled(page, app, shown)
    diff = changed(shown, hidden)
    assert diff.sum() >= 300, f"only {diff.sum()} pixels changed when the arrows were hidden"
    rows, cols = np.nonzero(diff)         # what changed is at the tool: a small part of the canvas
    assert np.ptp(rows) < 0.6 * diff.shape[0] and np.ptp(cols) < 0.6 * diff.shape[1], (np.ptp(rows), np.ptp(cols))
    s.set_speed(math.inf)
    s.pause(False)
    assert s.wait_idle(TIMEOUT_S)
    assert s.snapshot().rows[-1].status == "ok"


def test_dragging_the_table_moves_the_next_trials_contact(page, app):
    from test_app_browser import _project

    s = app.session
    page.get_by_role("tab", name="View").click()
    page.get_by_role("button", name="Camera: Top").click()  # a preset ends following the tool
    assert s.wait_until(lambda _: not app._following, TIMEOUT_S)
    s.set_speed(math.inf)
    s.run(1)                                                # where the table is met before the move
    assert s.wait_idle(TIMEOUT_S)
    z_before = s.experiment.trials[-1].contacts[0].true_position_m[2]
    old = s.snapshot().geom_positions["table"].copy()
    handle = old + app._env_offset["table"]
    cam = _client(app).camera                               # the start-up view: the handle's corner in sight
    cam.position, cam.look_at = scene_view.CAMERA_POSITION, scene_view.CAMERA_LOOK_AT
    assert s.wait_until(lambda _: np.allclose(cam.look_at, scene_view.CAMERA_LOOK_AT, atol=1e-3), TIMEOUT_S)
    time.sleep(2.0)  # software WebGL draws the new view
    box = page.locator("canvas").first.bounding_box()
    u, v = _project(cam, box, handle + [0.0, 0.0, 0.12])   # on the handle's z arrow
    _save("app_move_before.png", page.screenshot())
    page.mouse.move(u, v)
    page.mouse.down()
    for i in range(10):
        page.mouse.move(u, v + 3 * (i + 1))                 # down
    page.mouse.up()
    assert s.wait_until(lambda snap: snap.geom_positions["table"][2] < old[2] - 0.01, TIMEOUT_S)
    new = s.snapshot().geom_positions["table"]
    np.testing.assert_allclose(new[:2], old[:2], atol=1e-6)                         # along z only
    assert s.wait_until(lambda _: np.allclose(app.view.env_nodes["table"].position, new), TIMEOUT_S)
    page.get_by_role("tab", name="Run").click()
    page.get_by_role("button", name="Run one trial").click()
    assert s.wait_until(lambda snap: snap.trial is not None or snap.rows[-1].index > len(s.experiment.trials) - 1,
                        TIMEOUT_S)
    assert s.wait_idle(TIMEOUT_S)
    c = s.experiment.trials[-1].contacts[0]
    assert c.detected and c.true_position_m[2] == pytest.approx(z_before + new[2] - old[2], abs=3e-3)
    assert s.experiment.user_moves[-1]["new_m"] == new.tolist()
