"""Issue 16 item 3 in Chromium: the replay slider moves the robot in the app, choosing an older trial
poses it from that trial; a recording downloaded from the page opens from file:// in a fresh page
with the app stopped, and its robot moves."""

import math
import socket
import time

import numpy as np
import pytest

from cc_viz.batch import args as cli_args
from cc_viz.batch import replay
from cc_viz.viz import app as app_mod

import pages  # noqa: E402 - same directory (rootdir import)
from pages import open_page  # noqa: E402 - same directory (rootdir import)
from test_render import changed  # noqa: E402

TIMEOUT_S = pages.TIMEOUT_S   # one generous wait for every browser test (pages.py)
B = "robot/panda_link7"


@pytest.fixture(scope="module")
def app():
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    a.stopped = False
    yield a
    if not a.stopped:
        a.stop()


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, close_notices=True, accept_downloads=True)
    pg.get_by_role("button", name="Run one trial").click()
    assert app.session.wait_until(lambda s: s.last_trial is not None and app.replay._last is s.last_trial
                                  and s.trial is None, TIMEOUT_S)
    yield pg
    pg.close()


def _number_box(page, label):
    slider = page.locator(f'label:text-is("{label}")').get_attribute("for")
    return page.locator(f'[id="{slider}"]').locator("xpath=../..").locator("input:not([type=hidden])")


def _hand(app) -> np.ndarray:
    return np.asarray(app.view.body_nodes[B].position, dtype=float)


def _settled(page, timeout_s=TIMEOUT_S) -> np.ndarray:
    """The canvas once two screenshots 0.5 s apart agree (software rendering takes its time)."""
    deadline = time.monotonic() + timeout_s
    prev = pages.canvas(page)
    while time.monotonic() < deadline:
        time.sleep(0.5)
        cur = pages.canvas(page)
        if changed(prev, cur).sum() < 50:
            return cur
        prev = cur
    raise AssertionError("the canvas never settled")


def test_the_replay_slider_moves_the_robot_in_the_app(page, app):
    last = app.session.snapshot().last_trial
    kin = replay.Kinematics(app.session.snapshot().scene)
    b = list(app.view.body_nodes).index(B)
    images = []
    for t in (0.2, 1.8):
        box = _number_box(page, "Replay time [s]")
        box.fill(str(t))
        box.press("Enter")
        want = kin.pose(last.series["q"][replay.step_at(last.series["t"], t)]).xpos[app.view.body_ids[b]]
        assert app.session.wait_until(lambda s: np.allclose(_hand(app), want, atol=1e-9), TIMEOUT_S)
        images.append(_settled(page))
    assert changed(*images).sum() > 2000                       # the arm moved on the page
    page.get_by_role("button", name="Back to live").click()
    live = app.session.snapshot().xpos[app.view.body_ids[b]]
    assert app.session.wait_until(lambda s: np.allclose(_hand(app), live, atol=1e-9), TIMEOUT_S)


def test_choosing_an_older_trial_on_the_page_poses_the_robot_from_it(page, app):
    """Two trials: at 1.75 s (where their approaches differ) trial 1's arm stands elsewhere than trial 2's."""
    page.get_by_role("button", name="Run one trial").click()
    assert app.session.wait_until(lambda s: s.trial is None and s.last_trial is not None and s.last_trial.index == 2
                                  and app.replay._last is s.last_trial, TIMEOUT_S)
    box = _number_box(page, "Replay time [s]")
    box.fill("1.75")
    box.press("Enter")
    records = app.session.experiment.records
    kin = replay.Kinematics(app.session.snapshot().scene)
    b = app.view.body_ids[list(app.view.body_nodes).index(B)]
    want = {i + 1: kin.pose(r.series["q"][replay.step_at(r.series["t"], 1.75)]).xpos[b] for i, r in enumerate(records)}
    assert np.linalg.norm(want[1] - want[2]) > 0.01
    assert app.session.wait_until(lambda s: np.allclose(_hand(app), want[2], atol=1e-9), TIMEOUT_S)
    before = _settled(page)
    field = page.locator('label:text-is("Trial")').first.get_attribute("for")
    page.locator(f'[id="{field}"]').click()
    options = page.get_by_role("option")
    options.first.wait_for(timeout=TIMEOUT_S * 1000)
    assert [o.inner_text().split(":")[0] for o in options.all()] == ["2", "1"]   # newest first
    page.get_by_role("option", name="1: ").click()
    assert app.session.wait_until(lambda s: app.replay.chosen == 1
                                  and np.allclose(_hand(app), want[1], atol=1e-9), TIMEOUT_S)
    assert changed(before, _settled(page)).sum() > 500                # the arm moved on the page


def test_a_downloaded_replay_plays_from_file_with_no_server(page, app, browser, tmp_path):
    assert app.replay.chosen == 1                                      # (the test before chose it)
    with page.expect_download(timeout=TIMEOUT_S * 1000) as info:
        page.get_by_role("button", name="Download trial (.html)").click()
    download = info.value
    assert download.suggested_filename == "approach-trial-001.html"
    path = tmp_path / download.suggested_filename
    download.save_as(path)
    port = app.port
    app.stop()
    app.stopped = True
    with pytest.raises(OSError):
        socket.create_connection(("127.0.0.1", port), timeout=1.0).close()   # no server left

    ctx = browser.new_context(viewport={"width": 1000, "height": 700})
    fresh = ctx.new_page()
    requests = []
    fresh.on("request", lambda r: requests.append(r.url))
    try:
        fresh.goto(path.as_uri() + pages.VIEW_QUERY)
        fresh.locator("#cc-viz-chart").wait_for(timeout=TIMEOUT_S * 1000)   # the charts travel with the page
        time_box = fresh.locator("input.mantine-NumberInput-input").first
        time_box.wait_for(timeout=TIMEOUT_S * 1000)
        fresh.locator("#cc-viz-charts summary").click()           # fold the charts away from the view
        fresh.locator("button.mantine-ActionIcon-root:not([aria-label])").first.click()   # the player's pause
        images = []
        for t in ("0.2", "2.0"):
            time_box.fill(t)
            time_box.press("Enter")
            images.append(_settled(fresh))
        assert changed(*images).sum() > 2000                     # the robot moved between the two times
        assert (images[0] != images[0][0, 0]).any(axis=-1).sum() > 10000   # a scene was drawn at all
        assert all(u.startswith(("file:", "data:", "blob:")) for u in requests), requests
    finally:
        ctx.close()
