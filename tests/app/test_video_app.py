"""The app's "Download trial (.mp4)" button (issue 29): the chosen trial's video is written on a
worker thread and sent to the page that clicked; a refusal or a failure (no OpenGL) is one
notification there and the app serves on."""

import threading

from cc_viz.batch import replay
from cc_viz.viz import video

from test_app import WAIT_S, FakeClient, app, person_clicks  # noqa: E402,F401 - same directory (app: its fixture)
from test_replay_app import one_trial  # noqa: E402


class NoteClient(FakeClient):
    """A stand-in browser whose notifications are handles (the spinner's is updated, then closed)."""

    def __init__(self):
        super().__init__()
        self.handles = []

    def add_notification(self, title, body, **kwargs):
        super().add_notification(title, body, **kwargs)
        note = Note(title, body, kwargs.get("loading", False))
        self.handles.append(note)
        return note


class Note:
    def __init__(self, title, body, loading):
        self.title, self.body, self.loading, self.removed = title, body, loading, False
        self.with_close_button, self.auto_close_seconds = False, None

    def remove(self):
        self.removed = True


def _wait_worker(app) -> None:
    for t in threading.enumerate():
        if t.name == "cc-viz-video":
            t.join(WAIT_S)


def test_before_any_trial_the_button_is_one_notification(app):
    client = NoteClient()
    app.replay.chosen = None
    assert app.replay.video.start(client) is None
    assert client.notifications == [("Nothing to film", "no trial has finished yet")]


def test_a_failing_renderer_is_one_error_notification_and_the_app_serves_on(app, monkeypatch):
    client = NoteClient()
    one_trial(app, client)

    def no_gl(*a, **k):
        raise video.VideoError("no OpenGL for MuJoCo's offscreen renderer: MUJOCO_GL=egl: ... "
                               "(Debian: apt-get install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0)")

    monkeypatch.setattr(video, "write_video", no_gl)
    person_clicks(app.replay.video.button, client)
    _wait_worker(app)
    titles = [t for t, _ in client.notifications]
    assert titles == ["Writing the video", "Video failed"]
    assert "apt-get install libegl1" in client.notifications[1][1]
    assert client.handles[0].removed and client.downloads == {}
    monkeypatch.undo()
    frames = app.frames
    assert app.session.wait_until(lambda s: app.frames > frames + 5, WAIT_S)   # still drawing
    assert app.replay.video._busy.acquire(blocking=False)                      # and free for the next one
    app.replay.video._busy.release()


def test_the_button_sends_the_chosen_trials_mp4_and_refuses_a_second_meanwhile(app):
    video.check()  # PyAV and an offscreen renderer, or a VideoError naming what is missing: never a skip
    client, other = NoteClient(), NoteClient()
    one_trial(app, client)
    f = app.replay.chosen_trial()
    worker = app.replay.video.start(client)
    assert worker is not None
    assert app.replay.video.start(other) is None                       # one video at a time
    assert other.notifications[0][0] == "Video refused"
    worker.join(WAIT_S * 4)
    name = video.file_name(app.session.snapshot().task.name, f.index)
    assert list(client.downloads) == [name]
    note = client.handles[0]
    assert note.title == "Video written" and not note.loading and note.with_close_button and name in note.body
    import io

    import av

    with av.open(io.BytesIO(client.downloads[name])) as container:
        stream = container.streams.video[0]
        frames = [fr for fr in container.decode(stream)]
    assert len(frames) == len(replay.frame_steps(f.series["t"], video.FPS))
    assert (frames[0].width, frames[0].height) == (video.WIDTH, video.HEIGHT)
