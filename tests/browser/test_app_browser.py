"""The app in Debian's Chromium: it renders, and a person's clicks, typing and drags reach Python.

One app (zigzag, low-poly meshes) and one page for the module; every wait is on a condition.
Screenshots go to test-artifacts/; with CC_VIZ_SAVE_SCREENSHOT=1 the mid-trial one is also saved
as static/app.png (the README's picture).
"""

import io
import math
import os
import pathlib
import shutil
import time

import numpy as np
import pytest
from PIL import Image

from cc_viz.trial import trial as trial_mod

import pages  # noqa: E402 - same directory (rootdir import)
from pages import open_page, project as _project  # noqa: E402 - same directory (rootdir import)
from test_render import non_background, table_mask  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
TIMEOUT_S = pages.TIMEOUT_S   # one generous wait for every browser test (pages.py)
VIEWPORT = {"width": 1280, "height": 720}


@pytest.fixture(scope="module")
def app():
    with pages.running_app("zigzag") as a:
        yield a


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, viewport=VIEWPORT)
    yield pg
    pg.close()


def _canvas_image(page) -> tuple[np.ndarray, bytes]:
    png = page.locator("canvas").first.screenshot()
    return np.asarray(Image.open(io.BytesIO(png)).convert("RGB")), png


def _save(name: str, png: bytes) -> pathlib.Path:
    ARTIFACTS.mkdir(exist_ok=True)
    path = ARTIFACTS / name
    path.write_bytes(png)
    return path


def test_the_page_renders_the_scene(page):
    t0 = time.monotonic()
    while True:  # the first frame takes 5-10 s (shader compile in software WebGL)
        img, png = _canvas_image(page)
        table, content = table_mask(img).mean(), non_background(img).mean()
        if (table > 0.03 and content > 0.2) or time.monotonic() - t0 > TIMEOUT_S:
            break
        time.sleep(0.25)
    _save("app_start.png", png)
    assert content > 0.2, f"only {content:.1%} of the canvas differs from the background"
    assert table > 0.03, f"only {table:.1%} of the canvas has the table's colour"


def test_dragging_the_guess_moves_the_belief(page, app):
    s = app.session
    guess = np.array(s.accepted_task.contact("table").guess_m)
    camera = next(iter(app.server.get_clients().values())).camera
    box = page.locator("canvas").first.bounding_box()
    u, v = _project(camera, box, guess + [0.0, 0.0, 0.05])  # on the gizmo's z arrow
    page.mouse.move(u, v)
    page.mouse.down()
    for i in range(10):
        page.mouse.move(u, v - 4 * (i + 1))
    page.mouse.up()
    assert s.wait_until(lambda snap: snap.beliefs["table"].mean[2] > guess[2] + 0.01, TIMEOUT_S)
    mean = s.snapshot().beliefs["table"].mean
    np.testing.assert_allclose(mean[:2], guess[:2], atol=1e-6)           # along z only
    np.testing.assert_allclose(s.accepted_task.contact("table").guess_m, mean, atol=1e-9)
    assert s.wait_until(lambda snap: np.allclose(app.beliefs["table"].ellipsoid.position, mean), TIMEOUT_S)


def test_confidence_typed_on_the_page_changes_lambda(page, app):
    page.get_by_role("tab", name="Task").click()
    slider = page.locator('label:text-is("Confidence")').get_attribute("for")
    box = page.locator(f'[id="{slider}"]').locator("xpath=../..").locator("input:not([type=hidden])")
    box.fill("0.8")
    box.press("Enter")
    assert app.session.wait_until(lambda s: abs(s.lam - 4.6416) < 1e-3, TIMEOUT_S)
    assert app.session.wait_idle(TIMEOUT_S)
    assert app.session.experiment.settings.lam == pytest.approx(4.64163, rel=1e-5)
    page.get_by_role("tab", name="Run").click()


def test_the_run_button_runs_a_trial(page, app):
    s = app.session
    s.reset_learning()
    s.set_speed(1.0)  # real time, so the screenshot catches the trial in its transition phase
    page.get_by_role("button", name="Run one trial").click()
    assert s.wait_until(lambda snap: snap.trial is not None and snap.trial.t > 3.0, TIMEOUT_S)
    s.pause(True)  # hold the trial still while software WebGL takes its seconds per screenshot
    assert s.wait_until(lambda snap: snap.paused, TIMEOUT_S)
    for close in page.locator(".mantine-Notification-root button").all():  # the software-WebGL notice
        close.click()
    time.sleep(0.5)  # the view thread's next frames (trace flushes at 10 Hz)
    path = _save("app.png", page.screenshot())
    s.pause(False)
    if os.environ.get("CC_VIZ_SAVE_SCREENSHOT") == "1":
        shutil.copy(path, ROOT / "static" / "app.png")
    s.set_speed(math.inf)
    assert s.wait_idle(TIMEOUT_S)
    rows = s.snapshot().rows
    assert len(rows) == 1 and rows[0].status == "ok" and rows[0].contacts[0].detected
    page.get_by_role("tab", name="Results").click()
    assert page.get_by_text(f"{rows[0].completion_time_s:.2f}").first.is_visible()
    page.get_by_role("tab", name="Run").click()


def test_a_second_browser_leaving_mid_trial_changes_nothing(browser, page, app):
    s = app.session
    other = browser.new_page(viewport={"width": 640, "height": 480})
    try:
        other.goto(pages.url(app.port))
        assert s.wait_until(lambda snap: len(app.server.get_clients()) == 2, TIMEOUT_S), pages.state(app)
        # Started here, not by a click on the other page: on a loaded machine that click took longer
        # than the whole trial at 0.5x (seen on CI), so the page left after the trial, not during it.
        s.set_speed(0.5)
        s.run(1)
        assert s.wait_until(lambda snap: snap.trial is not None and snap.trial.k > 200, TIMEOUT_S), pages.state(app)
        s.pause(True)  # held mid-trial however long closing the page takes
        assert s.wait_until(lambda snap: snap.paused and snap.trial is not None, TIMEOUT_S), pages.state(app)
    finally:
        other.close()
    assert s.wait_until(lambda snap: len(app.server.get_clients()) == 1, TIMEOUT_S), pages.state(app)
    k = s.snapshot().trial.k
    s.pause(False)
    # it goes on (on a loaded machine it may even have finished meanwhile: then the rows say so)
    assert s.wait_until(lambda snap: snap.trial is None or snap.trial.k > k + 200, TIMEOUT_S), pages.state(app)
    s.set_speed(math.inf)
    assert s.wait_idle(TIMEOUT_S)
    assert s.snapshot().rows[-1].status == "ok" and len(s.snapshot().rows) == 2
    page.get_by_text("2 trials done").first.wait_for(timeout=TIMEOUT_S * 1000)  # the page that stayed follows


def test_an_exception_in_a_trial_is_shown_on_every_page(browser, page, app, monkeypatch):
    real = trial_mod.Trial._run_compiled  # each call of the compiled step

    def broken(self):
        if self.t > 0.1:
            raise RuntimeError("forced failure in the browser test")
        return real(self)

    other = browser.new_page(viewport={"width": 640, "height": 480})
    try:
        other.goto(pages.url(app.port))
        assert app.session.wait_until(lambda snap: len(app.server.get_clients()) == 2, TIMEOUT_S), pages.state(app)
        monkeypatch.setattr(trial_mod.Trial, "_run_compiled", broken)
        page.get_by_role("button", name="Run one trial").click()
        for pg in (page, other):  # the error reaches the page that ran the trial and the one watching
            try:
                pg.get_by_text("forced failure in the browser test", exact=False).first.wait_for(
                    timeout=TIMEOUT_S * 1000)
            except Exception as e:  # noqa: BLE001 - Playwright's timeout, told with the app's state
                raise AssertionError(pages.state(app)) from e
    finally:
        other.close()  # (a page left open would slow every later test)
    monkeypatch.setattr(trial_mod.Trial, "_run_compiled", real)
    page.get_by_role("button", name="Run one trial").click()   # the server keeps serving
    assert app.session.wait_until(lambda snap: len(snap.rows) == 4, TIMEOUT_S), \
        [r.status for r in app.session.snapshot().rows]
    assert app.session.wait_idle(TIMEOUT_S)
    assert [r.status for r in app.session.snapshot().rows][-2:] == [
        "error: RuntimeError: forced failure in the browser test", "ok"]
