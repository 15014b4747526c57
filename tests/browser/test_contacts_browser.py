"""Issue 27 in Chromium: the three example tasks of contacts made and broken, any normal and a
turning tool (lift_and_retouch, ramp, tilt) each run one trial from the page, with each contact's
normal in the scene and the made / broken times in the Results tab.

One app (started on lift_and_retouch, low-poly meshes) and one page for the module; ramp and tilt
are chosen from the page's Task list. The scene's normals are read from the server's scene nodes
(``/contacts/<name>/normal`` and ``normal_at_contact``); on the ramp the page's pixels are checked
too: hiding the normals from the View tab changes the canvas along the projected arrow. With
CC_VIZ_SAVE_SCREENSHOT=1 that page (ramp, Results tab open) is saved as static/app_normals.png.
"""

import math
import os
import shutil
import time

import numpy as np
import pytest

from cc_viz.viz.status_text import NOT_BROKEN

import pages  # noqa: E402 - same directory (rootdir import)
from pages import choose_task, close_notifications, open_page, project  # noqa: E402 - same directory
from test_app_browser import ROOT, _save  # noqa: E402
from test_lab_browser import _changed_and_settled, _client  # noqa: E402
from test_render import changed  # noqa: E402

TIMEOUT_S = pages.TIMEOUT_S   # one generous wait for every browser test (pages.py)
VIEWPORT = {"width": 960, "height": 600}       # smaller: software WebGL draws it faster
PICTURE_VIEWPORT = {"width": 1280, "height": 720}   # the README's picture (CC_VIZ_SAVE_SCREENSHOT=1)
UP = (0.0, 0.0, 1.0)
RAMP = (0.0, -math.sin(math.radians(20.0)), math.cos(math.radians(20.0)))   # the 20-degree ramp's normal
#: task -> contact -> (its normal, broken by a segment of the task), in the order the tests run
EXAMPLES = {"lift_and_retouch": {"first": (UP, True), "second": (UP, False)},
            "ramp": {"ramp": (RAMP, False)},
            "tilt": {"table": (UP, True)}}
#: Where the ramp's picture looks from and at [m] (front right, level with the ramp: its slope shows).
RAMP_CAMERA = ((1.0, -0.05, 0.2), (0.5, 0.0, 0.1))


@pytest.fixture(scope="module")
def app():
    with pages.running_app("lift_and_retouch") as a:
        yield a


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, viewport=VIEWPORT, close_notices=True)
    yield pg
    pg.close()


def _arrow(handle) -> tuple[np.ndarray, np.ndarray]:
    """(start, end) [m] of a one-arrow scene node."""
    (start, end), = np.asarray(handle.points, float)
    return start, end


def _check_arrow(handle, start_m, normal) -> None:
    start, end = _arrow(handle)
    np.testing.assert_allclose(start, start_m, atol=1e-6)
    np.testing.assert_allclose((end - start) / np.linalg.norm(end - start), normal, atol=1e-4)


def _contacts_table(page, names) -> tuple[list[list[str]], list[int]]:
    """The Results tab's "Contacts made and broken" table once it lists trial 1's ``names``: its
    cells' texts, row by row (the header first), and how many lines each header cell takes."""
    table = page.locator("table", has_text="broken").first
    t0 = time.monotonic()
    while True:
        table.wait_for(timeout=TIMEOUT_S * 1000)
        rows = table.evaluate("t => [...t.rows].map(r => [...r.cells].map(c => c.innerText.trim()))")
        if [r[1] for r in rows[1:]] == list(names) or time.monotonic() - t0 > TIMEOUT_S:
            break
        time.sleep(0.2)
    lines = table.evaluate("""t => [...t.rows[0].cells].map(c => {
        const r = document.createRange(); r.selectNodeContents(c);
        return new Set([...r.getClientRects()].map(x => Math.round(x.top))).size; })""")
    return [[cell.replace("\u00a0", " ") for cell in r] for r in rows], lines


@pytest.mark.parametrize("task", list(EXAMPLES))
def test_an_example_task_runs_in_chromium_with_its_normals_and_made_and_broken_times(page, app, task):
    s = app.session
    expected = EXAMPLES[task]
    if s.snapshot().task_label != task:
        choose_task(page, task)
    assert s.wait_until(lambda snap: snap.task_label == task and app.shown_task_gen == snap.task_gen
                        and app._shown.get("params") is not None, TIMEOUT_S)
    nodes = app.server.scene._handle_from_node_name
    beliefs = s.snapshot().beliefs
    for name, (normal, _) in expected.items():    # before the trial: at the belief's mean, as planned
        assert nodes[f"/contacts/{name}/normal"].visible and not nodes[f"/contacts/{name}/normal_at_contact"].visible
        _check_arrow(nodes[f"/contacts/{name}/normal"], beliefs[name].mean, normal)

    page.get_by_role("tab", name="Run").click()
    page.get_by_role("button", name="Run one trial").click()
    assert s.wait_until(lambda snap: len(snap.rows) == 1, TIMEOUT_S) and s.wait_idle(TIMEOUT_S)
    entry = s.experiment.trials[-1]
    assert entry.status == "ok", entry.status
    assert s.wait_until(lambda _: all(app.normals[n].made and app.normals[n].released == broken
                                      and nodes[f"/contacts/{n}/normal_at_contact"].visible
                                      and not nodes[f"/contacts/{n}/normal"].visible
                                      for n, (_, broken) in expected.items()), TIMEOUT_S)
    for name, (normal, broken) in expected.items():   # made: from the contact point, the normal used
        c = entry.contact(name)
        assert nodes[f"/contacts/{name}/normal_at_contact"].visible and not nodes[f"/contacts/{name}/normal"].visible
        _check_arrow(nodes[f"/contacts/{name}/normal_at_contact"], c.contact_point_m, normal)
        assert (c.released_at_s is not None) == broken

    page.get_by_role("tab", name="Results").click()
    rows, lines = _contacts_table(page, list(expected))
    assert rows[0] == ["#", "contact", "made [s]", "broken [s]", "normal"]
    assert lines == [1] * 5, f"header cells take {lines} lines"
    for row, (name, (normal, broken)) in zip(rows[1:], expected.items()):
        c = entry.contact(name)
        assert row[:2] == ["1", name]
        assert float(row[2]) == pytest.approx(c.detected_at_s, abs=0.006)
        if broken:   # a number, after it was made
            assert float(row[3]) == pytest.approx(c.released_at_s, abs=0.006) and float(row[3]) > float(row[2])
        else:
            assert row[3] == NOT_BROKEN
        assert row[4] == "(" + ", ".join(f"{round(x, 2) + 0.0:.2f}" for x in normal) + ")"
    if task == "ramp":
        _ramp_normal_on_the_page(page, app, entry.contact("ramp"))
    page.get_by_role("tab", name="Run").click()


def _settled(page) -> np.ndarray:
    """The canvas once two screenshots 1 s apart agree."""
    before, t0 = pages.canvas(page), time.monotonic()
    while time.monotonic() - t0 < TIMEOUT_S:
        time.sleep(1.0)
        now = pages.canvas(page)
        if not changed(before, now).any():
            return now
        before = now
    raise AssertionError(f"the canvas did not settle in {TIMEOUT_S} s")


def _ramp_normal_on_the_page(page, app, contact) -> None:
    """The ramp's normal as the page draws it: the robot reset (away from the arrow), a camera that
    sees the slope; hiding the normals changes the canvas along the projected arrow only."""
    s = app.session
    s.reset_robot()
    assert s.wait_idle(TIMEOUT_S) and s.wait_until(lambda _: not app._normal_in_tool, TIMEOUT_S)
    save = os.environ.get("CC_VIZ_SAVE_SCREENSHOT") == "1"
    if save:
        page.set_viewport_size(PICTURE_VIEWPORT)
    client = _client(app)
    position, look_at = RAMP_CAMERA
    with client.atomic():
        client.camera.up_direction = (0.0, 0.0, 1.0)
        client.camera.position = position
        client.camera.look_at = look_at
    cam = client.camera   # the page reports its camera back
    assert s.wait_until(lambda _: np.allclose(cam.position, position, atol=1e-3)
                        and np.allclose(cam.look_at, look_at, atol=1e-3), TIMEOUT_S)
    close_notifications(page)
    corner = (5, page.viewport_size["height"] - 5)
    page.mouse.move(*corner)   # no tooltip in the picture (nor over the canvas below)
    _settled(page)
    path = _save("app_normals.png", page.screenshot())
    if save:  # the README's picture
        shutil.copy(path, ROOT / "static" / "app_normals.png")
        page.set_viewport_size(VIEWPORT)

    page.get_by_role("tab", name="View").click()
    box = page.locator("canvas").first.bounding_box()
    a, b = (np.subtract(project(cam, box, p), (box["x"], box["y"])) for p in _arrow(app.normals["ramp"].at_contact))
    np.testing.assert_allclose(_arrow(app.normals["ramp"].at_contact)[0], contact.contact_point_m, atol=1e-6)
    d = (b - a) / np.linalg.norm(b - a)
    for attempt in range(3):  # a repaint of something else between the two pictures (seen once in a
        page.mouse.move(*corner)  # full run) spoils a pair: take another; the arrow must be there
        shown = _settled(page)    # (the panels may cover part of the canvas: this one with the View tab too)
        page.get_by_label("Contact normals").uncheck()
        assert s.wait_until(lambda _: not app.normals["ramp"].visible, TIMEOUT_S)
        page.mouse.move(*corner)
        hidden = _changed_and_settled(page, app, shown, min_px=60)
        page.get_by_label("Contact normals").check()
        assert s.wait_until(lambda _: app.normals["ramp"].visible, TIMEOUT_S)
        rows, cols = np.nonzero(changed(shown, hidden))
        px = np.column_stack([cols, rows]).astype(float)          # (x, y) canvas pixels
        along = (px - a) @ d
        off = np.abs((px - a) @ np.array([-d[1], d[0]]))
        near = (off < 15) & (along > -15) & (along < np.linalg.norm(b - a) + 15)
        if near.mean() > 0.9:
            break
        print(f"attempt {attempt + 1}: {near.mean():.0%} of {len(px)} changed pixels along the arrow")
    assert near.mean() > 0.9, f"{near.mean():.0%} of {len(px)} changed pixels lie along the projected arrow"
    assert np.ptp(along[near]) > 0.6 * np.linalg.norm(b - a), "the changed pixels do not run the arrow's length"
    w, v = np.linalg.eigh(np.cov((px[near] - px[near].mean(0)).T))   # their main axis: the arrow's direction
    # (measured 0.1 degrees; a vertical arrow would be 20 degrees off in this view)
    angle = math.degrees(math.acos(min(1.0, abs(v[:, -1] @ d))))
    assert angle < 5.0, f"the changed pixels run {angle:.1f} degrees off the projected arrow"
