"""Uploading a task through the app's upload button (in-process, the way viser delivers a file):
an accepted task joins every page's Task list and runs; a refused one is one notification per
problem to the page that uploaded, and nothing changes."""

import math

import pytest
import viser

from cc_viz.batch import args as cli_args
from cc_viz.learning import rundir
from cc_viz.model import scene
from cc_viz.task import generate, load as task_load, upload
from cc_viz.viz import app as app_mod

from uploads import zip_bytes as _zip  # tests/uploads.py (tests/ is on sys.path: conftest)
from test_app import WAIT_S, FakeClient, _wait_frame, on_viser_loop, person_sets  # noqa: E402 - same directory

ZIGZAG = (scene.SCENES_DIR / "zigzag.toml").read_text()
MINE = ZIGZAG.replace('name = "zigzag"', 'name = "my zigzag"').encode()


class Page(FakeClient):
    def __init__(self, client_id=1):
        super().__init__()
        self.client_id = client_id


def person_uploads(app, page, name: str, content: bytes) -> None:
    button = app.controls.upload.button
    button._impl.value = viser.UploadedFile(name, content)  # what viser does when a transfer completes
    for cb in button._impl.update_cb:
        on_viser_loop(button, lambda cb=cb: cb(viser.GuiEvent(page, page.client_id, button)))


@pytest.fixture
def app(tmp_path):
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True, out=tmp_path / "runs"), speed=math.inf)
    yield a
    a.stop()


def test_an_accepted_upload_joins_the_task_list_and_runs(app, tmp_path):
    page = Page()
    person_uploads(app, page, "mine.toml", MINE)
    assert page.notifications == [("Task added", "upload: my zigzag: choose it in the Task list (every page has it now)")]
    s = app.session
    assert list(s.choices)[-1] == "upload: my zigzag"
    assert _wait_frame(app, lambda: "upload: my zigzag" in app.controls.task.options)
    assert app.controls.task.value == "approach"                 # the loaded task is not changed
    stored = s.choices["upload: my zigzag"]
    assert stored.parent.parent == tmp_path / "runs" / "uploads" and stored.read_bytes() == MINE

    person_sets(app.controls.task, "upload: my zigzag", page)
    assert s.wait_idle(WAIT_S)
    assert s.snapshot().task_label == "upload: my zigzag" and s.experiment.task.name == "my zigzag"
    app.session.run(1)
    assert s.wait_idle(WAIT_S)
    assert [r.status for r in s.snapshot().rows] == ["ok"]
    save_dir = s.snapshot().save_dir
    assert save_dir == tmp_path / "runs" / "upload__my_zigzag" and (save_dir / "state.json").is_file()
    resumed, _ = rundir.load_run(save_dir)                        # the run resumes from the kept upload
    assert resumed.task.environment_path == (scene.SCENES_DIR / "table.xml").resolve()
    assert resumed.task.name == "my zigzag" and len(resumed.trials) == 1


def test_a_task_and_its_environment_uploaded_one_after_the_other(app):
    gen = generate.generate(3)
    page, other = Page(1), Page(2)
    person_uploads(app, page, "generated_3.toml", gen.toml.encode())
    person_uploads(app, other, "generated_3.xml", gen.mjcf.encode())   # another page's file is its own
    assert page.notifications[0][0] == "Upload held" and "now upload generated_3.xml" in page.notifications[0][1]
    assert other.notifications[0][0] == "Upload held" and "now upload the task TOML" in other.notifications[0][1]
    person_uploads(app, page, "generated_3.xml", gen.mjcf.encode())
    assert page.notifications[-1][0] == "Task added"
    task = app.session._load("upload: generated_3")
    assert task.contacts == gen.task.contacts
    assert task.environment_path.parent.parent == app.session.upload_dir
    app.session.select_task("upload: generated_3")
    app.session.run(1)
    assert app.session.wait_idle(WAIT_S) and [r.status for r in app.session.snapshot().rows] == ["ok"]
    resumed, _ = rundir.load_run(app.session.snapshot().save_dir)   # its own environment, kept with it
    assert resumed.task.environment_path == task.environment_path and resumed.scene.env_geoms.keys() == {
        "table", "platform", "wall", "stop", "floor"}


def test_a_refused_upload_is_one_notification_per_problem_and_changes_nothing(app, tmp_path):
    page = Page()
    before = (dict(app.session.choices), app.session.posted)
    bad = ZIGZAG.replace("target_force_n = 8.0", "target_force_n = 80.0").replace("confidence = 0.95", "confidence = 2")
    person_uploads(app, page, "bad.toml", bad.encode())
    assert [t for t, _ in page.notifications] == ["Upload refused: bad.toml"] * 2
    assert "controller.confidence: must be a finite number strictly between 0 and 1, got 2" in page.notifications[0][1]
    assert "contact[0].target_force_n: must be a finite number > 0 and at most 50 [N], got 80.0" in page.notifications[1][1]
    person_uploads(app, page, "../../evil.toml", MINE)
    assert "no folders, '../' or absolute paths" in page.notifications[-1][1]
    gen = generate.generate(3)
    person_uploads(app, page, "g.zip", _zip({"generated_3.toml": gen.toml.encode(),
                                             "generated_3.xml": gen.mjcf.replace("<worldbody>", '<include file="/etc/passwd"/><worldbody>').encode()}))
    assert '<include file="/etc/passwd"> is refused' in page.notifications[-1][1]
    assert (dict(app.session.choices), app.session.posted) == before
    assert list((tmp_path / "runs" / "uploads").iterdir()) == []
    assert not app.notices_shown                                   # no other page was told


def test_an_unexpected_failure_is_one_error_and_the_app_serves_on(app, monkeypatch):
    def broken(files, root):
        raise RuntimeError("disk on fire")

    monkeypatch.setattr(upload, "accept", broken)
    page = Page()
    person_uploads(app, page, "mine.toml", MINE)
    assert page.notifications == [("Upload of mine.toml failed", "RuntimeError: disk on fire. Nothing was changed.")]
    monkeypatch.undo()
    person_uploads(app, page, "mine.toml", MINE)
    person_uploads(app, page, "mine.toml", MINE)                   # the same task again: a label of its own
    assert [k for k in app.session.choices if k.startswith("upload")] == ["upload: my zigzag", "upload: my zigzag (2)"]


def test_without_a_run_directory_uploads_are_refused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    try:
        page = Page()
        person_uploads(a, page, "mine.toml", MINE)
        assert page.notifications == [("Upload refused: mine.toml", "this app keeps no run directory (--out), where "
                                                                     "uploads are checked and kept")]
        assert list(tmp_path.iterdir()) == []
    finally:
        a.stop()


def test_the_session_applies_its_seed_and_keeps_at_most_so_many_uploads(tmp_path, monkeypatch):
    from cc_viz.app import session as session_mod, tasks as session_tasks
    from cc_viz.app.commands import Refused

    s = session_mod.Session(task="approach", seed=7, out=tmp_path)
    a = upload.accept({"mine.toml": MINE}, s.upload_dir)
    monkeypatch.setattr(session_tasks, "MAX_UPLOADED_TASKS", 2)
    assert [s.add_task(a.task, a.toml_path) for _ in range(2)] == ["upload: my zigzag", "upload: my zigzag (2)"]
    assert s._load("upload: my zigzag").seed == 7 and a.task.seed == 0    # the command line's seed wins
    with pytest.raises(Refused, match="already offers 2 uploaded tasks"):
        s.add_task(a.task, a.toml_path)
    assert len(s.choices) == len(task_load.builtin_tasks()) + 2 and s.posted == 2
