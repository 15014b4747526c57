"""Uploading a task from the page in Debian's Chromium: a good task (TOML, then the environment
it names) reaches a second page's Task list and runs from there; bad uploads are one
notification each on the uploading page only, and the task list stays as it was.

With CC_VIZ_SAVE_SCREENSHOT=1 the page after the upload is saved as static/app_upload.png (the
README's picture).
"""

import os
import pathlib
import shutil

import pytest

from cc_viz.model import scene
from cc_viz.task import generate

from pages import TIMEOUT_S, open_page, running_app  # noqa: E402 - same directory (rootdir import)
from uploads import zip_bytes as _zip  # tests/uploads.py

ROOT = pathlib.Path(__file__).resolve().parents[2]
ARTIFACTS = ROOT / "test-artifacts"
GEN = generate.generate(3)
LABEL = "upload: generated_3"


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with running_app("zigzag", out=tmp_path_factory.mktemp("runs")) as a:
        yield a


def _open(browser, app, n_clients, viewport):
    pg = open_page(browser, app, clients=n_clients, viewport=viewport, close_notices=True)
    pg.get_by_role("tab", name="Task").click()
    return pg


@pytest.fixture(scope="module")
def pages(browser, app):
    one = _open(browser, app, 1, {"width": 1280, "height": 720})
    two = _open(browser, app, 2, {"width": 960, "height": 600})   # smaller: software WebGL draws it faster
    yield one, two
    one.close()
    two.close()


def _upload(page, name: str, content: bytes) -> None:
    page.locator("input[type=file]").set_input_files(files=[{"name": name, "mimeType": "application/octet-stream",
                                                              "buffer": content}])


def _task_box(page):
    """The Task dropdown's input (found through its label, as a person reads it)."""
    field = page.locator('label:text-is("Task")').first.get_attribute("for")
    return page.locator(f'[id="{field}"]')


def _task_options(page) -> list[str]:
    """Open the page's Task dropdown, read its options, close it again."""
    box = _task_box(page)
    box.click()
    page.get_by_role("option").first.wait_for(timeout=TIMEOUT_S * 1000)
    options = [o.inner_text().strip() for o in page.get_by_role("option").all()]
    box.press("Escape")
    return options


def test_a_good_task_uploaded_on_one_page_is_chosen_and_run_on_another(pages, app):
    one, two = pages
    s = app.session
    _upload(one, "generated_3.toml", GEN.toml.encode())
    one.get_by_text("generated_3.toml is held: now upload generated_3.xml").first.wait_for(timeout=TIMEOUT_S * 1000)
    assert LABEL not in s.choices
    _upload(one, "generated_3.xml", GEN.mjcf.encode())
    one.get_by_text(f"{LABEL}: choose it in the Task list").first.wait_for(timeout=TIMEOUT_S * 1000)
    assert list(s.choices)[-1] == LABEL
    assert two.get_by_text("choose it in the Task list").count() == 0     # told to the page that uploaded only

    assert _task_options(two)[-1] == LABEL                                # every page's list has it
    _task_box(two).click()
    two.get_by_role("option", name=LABEL).click()                         # chosen on the other page
    assert s.wait_until(lambda snap: snap.task_label == LABEL, TIMEOUT_S)
    assert s.experiment.task.contact_names == GEN.task.contact_names
    two.get_by_role("tab", name="Run").click()
    two.get_by_role("button", name="Run one trial").click()
    assert s.wait_until(lambda snap: len(snap.rows) == 1, TIMEOUT_S)
    assert s.wait_idle(TIMEOUT_S)
    assert s.snapshot().rows[0].status == "ok"
    for pg in (one, two):    # the status line of both pages: the uploaded task, one trial done
        pg.get_by_text("1 trial done").first.wait_for(timeout=TIMEOUT_S * 1000)
        assert pg.get_by_text(LABEL, exact=True).count() >= 1
    two.get_by_role("tab", name="Task").click()
    ARTIFACTS.mkdir(exist_ok=True)
    shot = ARTIFACTS / "app_upload.png"
    shot.write_bytes(one.screenshot())
    if os.environ.get("CC_VIZ_SAVE_SCREENSHOT") == "1":
        shutil.copy(shot, ROOT / "static" / "app_upload.png")


@pytest.mark.parametrize("name, content, says", [
    ("bad.toml", (scene.SCENES_DIR / "zigzag.toml").read_text().replace("target_force_n = 8.0", "target_force_n = 80.0")
     .encode(), "contact[0].target_force_n: must be a finite number > 0 and at most 50 [N], got 80.0"),
    ("evil.zip", _zip({"generated_3.toml": GEN.toml.encode(),
                       "generated_3.xml": GEN.mjcf.replace("<worldbody>", '<include file="../../secret.xml"/><worldbody>')
                       .encode()}), '<include file="../../secret.xml"> is refused'),
], ids=["force-over-ceiling", "zip-with-include"])
def test_a_bad_upload_is_one_notification_on_that_page_and_changes_nothing(pages, app, name, content, says):
    one, two = pages
    s = app.session
    before = (list(s.choices), s.posted, s.snapshot().task_label)
    options = _task_options(one)
    _upload(one, name, content)
    one.get_by_text(says).first.wait_for(timeout=TIMEOUT_S * 1000)
    assert one.get_by_text(f"Upload refused: {name}").count() == 1
    assert two.get_by_text(f"Upload refused: {name}").count() == 0
    assert (list(s.choices), s.posted, s.snapshot().task_label) == before
    assert _task_options(one) == options == _task_options(two)
    assert len(list(s.upload_dir.iterdir())) == 1                      # the one good upload's directory
