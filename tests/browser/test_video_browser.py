"""Issue 29 in Chromium: the "Download trial (.mp4)" button sends a video that decodes (frame count,
size), and a downloaded replay page's charts follow its player (the cursor and the values shown
move to the time being played).

Every wait is on a state (a download, a DOM attribute), with generous timeouts for a loaded machine."""

import json
import re

import pytest

from cc_viz.batch import replay
from cc_viz.viz import video

from pages import TIMEOUT_S, open_page  # noqa: E402 - same directory (rootdir import)
import pages  # noqa: E402 - same directory (rootdir import)

MS = TIMEOUT_S * 1000
#: The chart geometry of cc_viz/viz/replay_charts.py's script: width, left and right margins [px].
W, L, R = 320, 42, 8


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with pages.running_app("approach", out=tmp_path_factory.mktemp("runs")) as a:
        yield a


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, close_notices=True, accept_downloads=True)
    pg.get_by_role("button", name="Run one trial").click()
    assert app.session.wait_until(lambda s: s.last_trial is not None and app.replay._last is s.last_trial
                                  and s.trial is None, TIMEOUT_S * 2)
    yield pg
    pg.close()


def test_the_video_button_downloads_a_decodable_mp4(page, app, tmp_path):
    import av

    video.check()  # PyAV and an offscreen renderer, or a VideoError naming what is missing: never a skip
    last = app.session.snapshot().last_trial
    button = page.get_by_role("button", name="Download trial (.mp4)")
    button.scroll_into_view_if_needed()
    with page.expect_download(timeout=MS * 3) as info:   # rendering in software GL: minutes on a busy machine
        button.click()
        page.locator(".mantine-Notification-root", has_text="Writing the video").first.wait_for(timeout=MS)
    download = info.value
    assert download.suggested_filename == "approach-trial-001.mp4"
    path = tmp_path / download.suggested_filename
    download.save_as(path)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = list(container.decode(stream))
    assert len(frames) == len(replay.frame_steps(last.series["t"], video.FPS))
    assert (frames[0].width, frames[0].height) == (video.WIDTH, video.HEIGHT)
    page.locator(".mantine-Notification-root", has_text="Video written").first.wait_for(timeout=MS)


def test_the_replay_pages_charts_follow_the_playhead(page, app, browser, tmp_path):
    button = page.get_by_role("button", name="Download trial (.html)")
    button.scroll_into_view_if_needed()
    with page.expect_download(timeout=MS) as info:
        button.click()
    path = tmp_path / info.value.suggested_filename
    info.value.save_as(path)
    data = json.loads(re.search(r'id="cc-viz-chart-data">(.*?)</script>', path.read_text()).group(1))
    t0, t1 = data["t"][0], data["t"][-1]

    ctx = browser.new_context(viewport={"width": 1000, "height": 700})
    fresh = ctx.new_page()
    try:
        fresh.goto(path.as_uri() + pages.VIEW_QUERY)
        fresh.locator("#cc-viz-chart canvas").first.wait_for(timeout=MS)
        time_box = fresh.locator("input.mantine-NumberInput-input").first
        time_box.wait_for(timeout=MS)
        fresh.locator("button.mantine-ActionIcon-root:not([aria-label])").first.click()   # the player's pause
        lefts = []
        for t in (0.5, 2.0):
            time_box.fill(str(t))
            time_box.press("Enter")
            fresh.wait_for_function("(t) => Math.abs(parseFloat(document.getElementById('cc-viz-charts')"
                                    ".getAttribute('data-playhead')) - t) < 0.05", arg=t0 + t, timeout=MS)
            shown = float(fresh.locator("#cc-viz-charts").get_attribute("data-playhead"))
            cursors = fresh.locator(".cc-viz-cursor")
            assert cursors.count() == 4                                 # one on each chart
            want = L + (shown - t0) / (t1 - t0) * (W - L - R)
            got = [float(c.evaluate("e => parseFloat(e.style.left)")) for c in cursors.all()]
            assert all(abs(x - want) < 1.0 for x in got), (got, want)
            legend = fresh.locator(".cc-viz-legend").first.inner_text()
            assert f"t = {shown:.2f} s" in legend and "actual" in legend
            lefts.append(got[0])
        assert lefts[1] - lefts[0] > 0.4 * (W - L - R) * 1.5 / (t1 - t0)   # moved right with the playhead
    finally:
        ctx.close()
