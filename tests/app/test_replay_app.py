"""Issue 16 items 3 and 6 in-process: the Record and replay folder poses the robot from the last
trial's joint angles, returns to live, and sends recordings; refusals and failures are one
notification to that page and the app serves on."""

import asyncio
import math
import threading

import numpy as np
import pytest
import viser

from cc_viz import cli, replay
from cc_viz.viz import app as app_mod, record

from test_app import WAIT_S, FakeClient, person_clicks, person_sets  # noqa: E402 - same directory


@pytest.fixture
def app():
    a = app_mod.start(cli.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    yield a
    a.stop()


def click(button, client):
    """A page's click, for plain (thread-pool) callbacks as well as async ones."""
    for cb in button._impl.click_cb if hasattr(button._impl, "click_cb") else button._impl.update_cb:
        out = cb(viser.GuiEvent(client, client.client_id, button))
        if asyncio.iscoroutine(out):
            asyncio.run(out)


def one_trial(app, client):
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_idle(WAIT_S)
    assert app.session.wait_until(lambda s: app.replay._last is s.last_trial and s.last_trial is not None, WAIT_S)
    return app.session.snapshot()


def hand_position(app) -> np.ndarray:
    return np.asarray(app.view.body_nodes["robot/panda_link7"].position, dtype=float)


def test_the_slider_poses_the_robot_from_the_recorded_joint_angles_and_back_to_live(app):
    client = FakeClient()
    snap = one_trial(app, client)
    panel, last = app.replay, snap.last_trial
    assert not panel.slider.disabled and panel.slider.max == pytest.approx(last.series["t"][-1], abs=0.01)
    live = snap.xpos[app.view.body_ids[list(app.view.body_nodes).index("robot/panda_link7")]]
    kin = replay.Kinematics(snap.scene)
    b = list(app.view.body_nodes).index("robot/panda_link7")
    for t in (0.3, 1.5):
        person_sets(panel.slider, t, client)
        k = replay.step_at(last.series["t"], t)
        want = kin.pose(last.series["q"][k]).xpos[app.view.body_ids[b]]
        assert app.session.wait_until(lambda s: np.allclose(hand_position(app), want, atol=1e-9), WAIT_S)
        assert np.linalg.norm(want - live) > 0.02          # not where the live robot is
        assert app.session.wait_until(lambda s: len(app.trace) == k // 10 + 1 + (k % 10 > 0), WAIT_S)
    assert panel.back.visible
    planned, learned = panel._planned[1][1]["table"].mean, snap.beliefs["table"].mean
    assert np.linalg.norm(planned - learned) > 1e-3            # trial 1 learned: the two differ
    region = app.beliefs["table"].ellipsoid
    assert app.session.wait_until(lambda s: np.allclose(region.position, planned), WAIT_S)  # what it planned with
    click(panel.back, client)
    assert app.session.wait_until(lambda s: np.allclose(hand_position(app), live, atol=1e-9), WAIT_S)
    assert app.session.wait_until(lambda s: np.allclose(region.position, learned), WAIT_S)   # live again
    assert panel.time_s is None and not panel.back.visible
    assert client.notifications == []


def test_a_trial_starting_leaves_the_replay(app):
    client = FakeClient()
    one_trial(app, client)
    person_sets(app.replay.slider, 0.5, client)
    assert app.replay.time_s == 0.5
    app.session.set_speed(1.0)
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_until(lambda s: s.trial is not None and app.replay.time_s is None, WAIT_S)


def test_scrubbing_or_downloading_before_any_trial_is_one_notification(app):
    client = FakeClient()
    person_sets(app.replay.slider, 0.5, client)
    click(app.replay.download_html, client)
    assert [t for t, _ in client.notifications] == ["Nothing to replay", "Nothing to record"]
    assert client.downloads == {} and app.replay.time_s is None


def test_downloads_send_the_last_trial_as_a_page_and_a_viser_file(app):
    client = FakeClient()
    one_trial(app, client)
    click(app.replay.download_html, client)
    click(app.replay.download_viser, client)
    assert sorted(client.downloads) == ["approach-trial-001.html", "approach-trial-001.viser"]
    page = client.downloads["approach-trial-001.html"].decode()
    assert "__VISER_EMBED_DATA__" in page and 'id="cc-viz-chart"' in page
    meta = record.read_viser(client.downloads["approach-trial-001.viser"])
    assert meta["durationSeconds"] > 1.0
    assert client.notifications == []
    # The regions drawn are the ones the trial planned with, not the learned ones after it.
    tape = app.replay.tape(app.session.snapshot())
    assert not np.allclose(tape.beliefs["table"].cov, app.session.snapshot().beliefs["table"].cov)


def test_a_failed_or_concurrent_recording_is_one_notification_and_the_app_serves_on(app, monkeypatch):
    client = FakeClient()
    one_trial(app, client)

    def broken(*a, **k):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(record, "record", broken)
    click(app.replay.download_html, client)
    assert client.notifications == [("Recording failed", "trial 1: RuntimeError: out of memory")]
    monkeypatch.undo()
    app.replay._recording.acquire()   # another page's recording in progress
    try:
        click(app.replay.download_viser, client)
    finally:
        app.replay._recording.release()
    assert [t for t, _ in client.notifications] == ["Recording failed", "Recording refused"]
    assert client.downloads == {}
    frames = app.frames
    one_trial(app, client)                                   # still serving: another trial, drawn
    assert app.session.wait_until(lambda s: app.frames > frames + 5, WAIT_S)
    assert len(app.session.snapshot().rows) == 2 and len(client.notifications) == 2
    assert threading.active_count() < 200
