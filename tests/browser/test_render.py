"""The scene really renders in a real browser: Chromium shows the table, robot and a belief region."""

import io
import pathlib
import time

import numpy as np
import viser
from PIL import Image

from cc_viz.viz.overlays import BeliefOverlay
from cc_viz.viz.scene_view import SceneView

ARTIFACTS = pathlib.Path(__file__).resolve().parents[2] / "test-artifacts"
BACKGROUND_RGB = np.array([255, 255, 255])  # viser's default canvas background
TIMEOUT_S = 60.0


def table_mask(img: np.ndarray) -> np.ndarray:
    """Pixels in the lit table's colour range (a warm tan: R > G > B by 12-45 each, not dark)."""
    r, g, b = (img[..., i].astype(int) for i in range(3))
    return (r - g >= 12) & (r - g <= 45) & (g - b >= 12) & (g - b <= 45) & (r >= 120)


def non_background(img: np.ndarray) -> np.ndarray:
    return np.abs(img.astype(int) - BACKGROUND_RGB).sum(-1) > 30


def changed(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.abs(a.astype(int) - b.astype(int)).sum(-1) > 40


def shot(canvas, settle_s: float = 1.0) -> tuple[bytes, np.ndarray]:
    time.sleep(settle_s)
    png = canvas.screenshot()
    return png, np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))


def test_scene_renders_in_chromium(browser, three_scene):
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    page = None
    try:
        view = SceneView(server, three_scene, low_poly=True)
        belief = BeliefOverlay(server, "/beliefs/table", (40, 90, 230))
        belief.set(np.array([0.55, 0.0, 0.05]), np.array([0.15, 0.10, 0.06]), np.array([1.0, 0.0, 0.0, 0.0]))
        page = browser.new_page(viewport={"width": 800, "height": 600})
        page.goto(f"http://127.0.0.1:{server.get_port()}")
        canvas = page.locator("canvas").first
        t0 = time.monotonic()
        while True:  # the first frame takes 5-10 s (shader compile in software WebGL)
            png = canvas.screenshot()
            img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"))
            table, content = table_mask(img).mean(), non_background(img).mean()
            if (table > 0.03 and content > 0.2) or time.monotonic() - t0 > TIMEOUT_S:
                break
            time.sleep(0.25)
        # The table shows first; under load the belief's mesh can come a frame or two later: shoot
        # the full scene again once it has settled.
        png, img = shot(canvas, settle_s=2.0)
        ARTIFACTS.mkdir(exist_ok=True)
        (ARTIFACTS / "render.png").write_bytes(png)
        assert content > 0.2, f"only {content:.1%} of the canvas differs from the background"
        assert table > 0.03, f"only {table:.1%} of the canvas has the table's colour"
        # The belief: the pixels that change when the ellipsoid is hidden are its own; there are
        # enough of them, and they are tinted blue (40, 90, 230) against the tan table.
        belief.visible = False
        png_nb, no_belief = shot(canvas)
        (ARTIFACTS / "render_no_belief.png").write_bytes(png_nb)
        region = changed(img, no_belief)
        print(f"table {table:.1%} content {content:.1%} belief {region.mean():.2%}")
        assert region.mean() > 0.004, f"only {region.mean():.2%} of the canvas changes when the belief is hidden"
        tint = img[region].astype(int) - no_belief[region].astype(int)   # what the ellipsoid adds
        assert np.mean(tint[:, 2] - tint[:, 0]) > 30, "the belief's pixels are not blue"
        # The robot: a good part of the canvas changes when it is hidden, none of it table-coloured
        # or belief-blue (the Panda is white and dark grey), and it sits above the table.
        view.robot_visible = False
        png_nr, no_robot = shot(canvas)
        (ARTIFACTS / "render_no_robot.png").write_bytes(png_nr)
        robot = changed(no_belief, no_robot)
        print(f"robot {robot.mean():.2%}")
        assert robot.mean() > 0.02, f"only {robot.mean():.2%} of the canvas changes when the robot is hidden"
        rgb = no_belief[robot].astype(int)
        grey = (np.abs(rgb[:, 0] - rgb[:, 1]) < 20) & (np.abs(rgb[:, 1] - rgb[:, 2]) < 20)
        assert grey.mean() > 0.6, f"only {grey.mean():.0%} of the robot's pixels are white or grey"
        assert table_mask(no_robot).mean() >= table - 0.005   # hiding the robot uncovers table, never hides it
    finally:
        if page is not None:
            page.close()
        server.stop()
