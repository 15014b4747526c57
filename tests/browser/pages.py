"""Opening the app in a Chromium page, as every browser test does, and what several do on it:
choosing a task, projecting a world point onto the page (not a test module)."""

import contextlib
import io
import math

import numpy as np
import viser.transforms as vtf
from PIL import Image

#: Every browser test's wait [s]: generous, as a 2-core machine with other work beside the tests
#: took over 90 s to show a page's first controls (waits are on states, so a quiet machine is fast).
TIMEOUT_S = 240.0
#: The 3-D view drawn at half the page's pixel density (viser's ``fixedDpr``): Chromium draws WebGL
#: in software here (SwiftShader, on every core), and a full-density 1280x720 frame of the scene
#: costs ~0.6 CPU-s, which starved the app and the other pages. The page's layout is unchanged.
VIEW_QUERY = "?fixedDpr=0.5"
NOTICES_TAKE_NO_CLICKS = ".mantine-Notifications-root, .mantine-Notifications-root * { pointer-events: none !important; }"


@contextlib.contextmanager
def running_app(task: str, **args):
    """The app on ``task`` on a free port (low-poly meshes, trials run as fast as they can; ``args``:
    more of the command line's ``Args``), stopped afterwards."""
    from cc_viz.batch import args as cli_args
    from cc_viz.viz import app as app_mod

    a = app_mod.start(cli_args.Args(task=task, port=0, low_poly=True, **args), speed=math.inf)
    try:
        yield a
    finally:
        a.stop()


def url(port: int) -> str:
    """The app's page on ``port``, as the tests open it (see VIEW_QUERY)."""
    return f"http://127.0.0.1:{port}/{VIEW_QUERY}"


def state(app) -> str:
    """What the app was doing (for a failed wait's message)."""
    snap = app.session.snapshot()
    trial = None if snap.trial is None else (snap.trial.index, snap.trial.k)
    return (f"posted {app.session.posted} applied {snap.applied}, clients {sorted(app.server.get_clients())}, "
            f"trial {trial}, rows {len(snap.rows)}, paused {snap.paused}, speed {snap.speed}, "
            f"view frames {app.frames}, notices shown {[n.title for n in app.notices_shown]}")


def open_page(browser, app, *, clients: int = 1, viewport=None, close_notices: bool = False, **page_args):
    """A page on ``app``, its GUI drawn and the session seeing ``clients`` pages; with
    ``close_notices`` the software-WebGL notice is closed and later notices take no clicks (they
    would cover the controls)."""
    pg = browser.new_page(viewport=viewport or {"width": 1280, "height": 720}, **page_args)  # (conftest: patient)
    pg.goto(url(app.port))
    pg.get_by_role("button", name="Run one trial").wait_for(timeout=TIMEOUT_S * 1000)
    assert app.session.wait_until(lambda s: len(app.server.get_clients()) == clients, TIMEOUT_S)
    if close_notices:
        close_notifications(pg)
        # A notice can come later (the software-WebGL one appears when the canvas starts, late on
        # a loaded machine) and would take a click meant for the control under it: the tests click
        # through notifications (reading them still works).
        pg.add_style_tag(content=NOTICES_TAKE_NO_CLICKS)
    return pg


def close_notifications(pg) -> None:
    """Close the notifications a page shows (one that closed itself meanwhile is skipped)."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout

    for close in pg.locator(".mantine-Notification-root button").all():
        try:
            close.click(timeout=3000)
        except PlaywrightTimeout:  # gone before the click: closed by itself
            pass


def choose_task(pg, label: str) -> None:
    """Choose ``label`` in the Task tab's Task list, as a person does (the Task tab stays open)."""
    pg.get_by_role("tab", name="Task").click()
    field = pg.locator('label:text-is("Task")').first.get_attribute("for")
    pg.locator(f'[id="{field}"]').click()
    pg.get_by_role("option", name=label, exact=True).click()


def project(camera, box: dict, p) -> tuple[float, float]:
    """World point [m] -> page pixel, through the client's camera (OpenCV axes, vertical fov);
    ``box``: the canvas's bounding box on the page."""
    R = vtf.SO3(np.asarray(camera.wxyz)).as_matrix()
    pc = R.T @ (np.asarray(p, float) - np.asarray(camera.position))
    f = (box["height"] / 2) / math.tan(camera.fov / 2)
    return box["x"] + box["width"] / 2 + f * pc[0] / pc[2], box["y"] + box["height"] / 2 + f * pc[1] / pc[2]


def canvas(page) -> np.ndarray:
    """The page's 3-D view as an RGB image (a screenshot of its first canvas)."""
    return np.asarray(Image.open(io.BytesIO(page.locator("canvas").first.screenshot())).convert("RGB"))
