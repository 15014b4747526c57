"""Issue 30's frozen page: while one page's upload is being checked (the slowest refused upload the
limits let through: a 1 MB TOML holding a 450,000-number array, seconds of parsing), the app
still answers every other client: each HTTP GET of the page, from a second client on loopback, in
under 1 s; and the upload ends refused, its notification on the page that sent it.

The second client is a process of its own: a thread of the test's process would stall with the app
whenever the check held the GIL (as adding 120,000 frames to a MuJoCo spec did) and start its
clock only afterwards, never seeing the freeze."""

import subprocess
import sys
import time

import pytest

from cc_viz.model import scene
from cc_viz.task import unpack

import pages  # noqa: E402 - same directory (rootdir import)
from pages import TIMEOUT_S, open_page  # noqa: E402 - same directory (rootdir import)

ZIGZAG = (scene.SCENES_DIR / "zigzag.toml").read_text()
SLOW = (ZIGZAG + "\nx = [" + "1," * 450_000 + "]\n").encode()   # the TOML limits allow it; the task checks refuse it
MAX_GET_S = 1.0        # the bound
MAX_GETS, MAX_LOOP_S = 2000, 120.0
#: The second client: GETs ``url`` until the stop file appears (at most so many, so long), one line
#: "<wall-clock start> <seconds taken>" each.
CLIENT = """
import os, sys, time, urllib.request
url, stop, n, limit = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
t0 = time.time()
for _ in range(n):
    if os.path.exists(stop) or time.time() - t0 > limit:
        break
    start = time.time()
    with urllib.request.urlopen(url, timeout=30) as r:
        assert r.status == 200 and r.read()
    print(start, time.time() - start, flush=True)
    time.sleep(0.02)
"""


@pytest.fixture
def app(tmp_path):
    with pages.running_app("zigzag", out=tmp_path / "runs") as a:
        yield a


def test_a_page_stays_responsive_while_an_upload_is_checked(browser, app, tmp_path):
    assert len(SLOW) <= unpack.MAX_FILE_BYTES
    panel = app.controls.upload
    checking = []                       # (start, end) of the check, by the clock the GETs use
    receive = panel.receive

    def timed_receive(*a):
        start = time.time()
        try:
            return receive(*a)
        finally:
            checking.append((start, time.time()))

    panel.receive = timed_receive       # the button's callback looks it up on each upload
    url = f"http://127.0.0.1:{app.port}/"
    stop, client = tmp_path / "stop", None
    pg = open_page(browser, app, close_notices=True)
    try:
        pg.get_by_role("tab", name="Task").click()
        client = subprocess.Popen([sys.executable, "-c", CLIENT, url, str(stop), str(MAX_GETS), str(MAX_LOOP_S)],
                                  stdout=subprocess.PIPE, text=True)
        time.sleep(1.0)                 # its first GETs (the page is loaded): the client is warm
        pg.locator("input[type=file]").set_input_files(files=[{"name": "slow.toml", "mimeType": "application/octet-stream",
                                                               "buffer": SLOW}])
        pg.get_by_text("contact[0].x: unknown field").first.wait_for(timeout=TIMEOUT_S * 1000)
        assert pg.get_by_text("Upload refused: slow.toml").count() == 1
        time.sleep(0.3)
        stop.touch()
        out, _ = client.communicate(timeout=MAX_LOOP_S)
    finally:
        pg.close()
        if client is not None and client.poll() is None:   # a failure above: end the client we started
            client.kill()
            client.wait()
    assert client.returncode == 0, "the second client's GET failed"
    gets = [tuple(map(float, line.split())) for line in out.splitlines()]   # (when it started, how long it took)
    assert len(checking) == 1
    start, end = checking[0]
    during = [dt for t, dt in gets if t <= end and t + dt >= start]   # the GETs the check overlapped
    worst = max(dt for _, dt in gets)
    print(f"\nthe check took {end - start:.2f} s; {len(during)} of {len(gets)} GETs during it; worst GET {worst * 1000:.0f} ms "
          f"(during the check {max(during, default=0) * 1000:.0f} ms)")
    assert end - start > 1.0, "the upload was checked too fast to show anything"
    assert len(during) >= 3, f"only {len(during)} GETs while the upload was checked"
    assert worst < MAX_GET_S, f"a GET took {worst:.2f} s"
