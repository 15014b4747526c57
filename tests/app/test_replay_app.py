"""Issue 16 items 3 and 6 in-process: the Record and replay folder poses the robot from the last
trial's joint angles, returns to live, and sends recordings; refusals and failures are one
notification to that page and the app serves on."""

import math
import threading

import numpy as np
import pytest

from cc_viz.batch import replay
from cc_viz.viz import record

from test_app import WAIT_S, FakeClient, app, person_clicks, person_sets  # noqa: E402,F401 - same directory (app: its fixture)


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
    person_clicks(panel.back, client)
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
    person_clicks(app.replay.download_html, client)
    assert [t for t, _ in client.notifications] == ["Nothing to replay", "Nothing to record"]
    assert client.downloads == {} and app.replay.time_s is None


def test_downloads_send_the_last_trial_as_a_page_and_a_viser_file(app):
    client = FakeClient()
    one_trial(app, client)
    person_clicks(app.replay.download_html, client)
    person_clicks(app.replay.download_viser, client)
    assert sorted(client.downloads) == ["approach-trial-001.html", "approach-trial-001.viser"]
    page = client.downloads["approach-trial-001.html"].decode()
    assert "__VISER_EMBED_DATA__" in page and 'id="cc-viz-chart"' in page
    meta = record.read_viser(client.downloads["approach-trial-001.viser"])
    assert meta["durationSeconds"] > 1.0
    assert client.notifications == []
    # The regions drawn are the ones the trial planned with, not the learned ones after it.
    tape = app.replay.tape(app.session.snapshot())
    assert not np.allclose(tape.beliefs["table"].cov, app.session.snapshot().beliefs["table"].cov)
    # Region entries and detection times are the trial's own, as in a recording made headless
    # (the chart's marks), not estimated from the path.
    rec = app.session.experiment.records[-1]
    assert len(rec.region_entries) == 1 and tape.region_entries == tuple(rec.region_entries)
    (c,) = [c for c in rec.contacts if c.detected]
    assert tape.detected[c.name][0] == c.time_s


def test_a_failed_or_concurrent_recording_is_one_notification_and_the_app_serves_on(app, monkeypatch):
    client = FakeClient()
    monkeypatch.setattr(app.replay.recordings, "idle_s", math.inf)   # nothing recorded ahead: the click records
    one_trial(app, client)
    app.replay.recordings.clear()

    def broken(*a, **k):
        raise RuntimeError("out of memory")

    monkeypatch.setattr(record, "record", broken)
    person_clicks(app.replay.download_html, client)
    assert client.notifications == [("Recording failed", "trial 1: RuntimeError: out of memory")]
    monkeypatch.undo()
    app.replay._recording.acquire()   # another page's recording in progress
    try:
        person_clicks(app.replay.download_viser, client)
    finally:
        app.replay._recording.release()
    assert [t for t, _ in client.notifications] == ["Recording failed", "Recording refused"]
    assert client.downloads == {}
    frames = app.frames
    one_trial(app, client)                                   # still serving: another trial, drawn
    assert app.session.wait_until(lambda s: app.frames > frames + 5, WAIT_S)
    assert len(app.session.snapshot().rows) == 2 and len(client.notifications) == 2
    assert threading.active_count() < 200


def test_an_older_trial_is_chosen_replayed_and_downloaded_with_its_own_angles_and_beliefs(app):
    """Issue 16 item 3: any finished trial, not only the last. Trial 1 (kept in full) and trial 2
    (thinned to every 20th step, as older trials are kept) after three trials."""
    client = FakeClient()
    panel = app.replay
    panel._shelf.keep_full = 1            # trial 2 is then an older, thinned one after three trials
    snaps = [one_trial(app, client) for _ in range(3)]
    full = {i + 1: r.series for i, r in enumerate(app.session.experiment.records)}   # not thinned yet (3 held)
    assert all(len(full[i]["t"]) > 1000 for i in full)
    labels = list(panel.chooser.options)
    assert [lab.split(":")[0] for lab in labels] == ["3", "2", "1"] and panel.chooser.value == labels[0]
    assert panel.chosen == 3 and not panel.chooser.disabled
    assert panel._shelf.get(2).stride == 20 and panel._shelf.get(1).stride == 1
    b = app.view.body_ids[list(app.view.body_nodes).index("robot/panda_link7")]
    kin = replay.Kinematics(snaps[0].scene)

    person_sets(panel.chooser, labels[2], client)                      # trial 1
    assert panel.chosen == 1 and panel.time_s is not None and panel.back.visible
    assert panel.slider.max == pytest.approx(full[1]["t"][-1], abs=0.01)
    moved = []
    for t in (0.3, 1.75):                 # in free space, then when the two trials' approaches differ
        person_sets(panel.slider, t, client)
        k = replay.step_at(full[1]["t"], t)
        pose = kin.pose(full[1]["q"][k])
        assert np.linalg.norm(pose.ee - full[1]["p"][k]) < 2e-3        # q and p are trial 1's own
        assert app.session.wait_until(lambda s: np.allclose(hand_position(app), pose.xpos[b], atol=1e-9), WAIT_S)
        k3 = replay.step_at(full[3]["t"], t)
        moved.append(np.linalg.norm(pose.xpos[b] - kin.pose(full[3]["q"][k3]).xpos[b]))
    assert moved[1] > 0.01                                             # trial 3 was elsewhere then
    planned1 = app.session.experiment.records[0].contacts[0].belief_mean_m   # what trial 1 planned with
    planned3 = app.session.experiment.records[2].contacts[0].belief_mean_m
    assert np.linalg.norm(planned1 - planned3) > 1e-3
    region = app.beliefs["table"].ellipsoid
    assert app.session.wait_until(lambda s: np.allclose(region.position, planned1, atol=1e-9), WAIT_S)

    person_clicks(panel.download_html, client)
    page = client.downloads["approach-trial-001.html"].decode()
    d1, d3 = f"{full[1]['t'][-1]:.2f} s", f"{full[3]['t'][-1]:.2f} s"
    assert d1 != d3 and f"trial 1 (ok, {d1})" in page and d3 not in page

    person_sets(panel.chooser, labels[1], client)                      # trial 2: every 20th step kept
    person_sets(panel.slider, 1.61, client)
    kept = panel._shelf.get(2).series
    k = replay.step_at(kept["t"], 1.61)
    j = int(np.flatnonzero(full[2]["t"] == kept["t"][k])[0])            # a step of the full series ...
    assert 1.61 - 0.02 < kept["t"][k] <= 1.61                          # ... at most 20 ms before
    want = kin.pose(kept["q"][k])
    assert np.allclose(want.ee, kin.pose(full[2]["q"][j]).ee) and np.linalg.norm(want.ee - full[2]["p"][j]) < 2e-3
    assert app.session.wait_until(lambda s: np.allclose(hand_position(app), want.xpos[b], atol=1e-9), WAIT_S)
    assert app.session.wait_until(lambda s: len(app.trace) == k + 1, WAIT_S)   # one trace point per kept step
    person_clicks(panel.download_viser, client)
    meta = record.read_viser(client.downloads["approach-trial-002.viser"])
    assert meta["durationSeconds"] == pytest.approx(full[2]["t"][-1] - full[2]["t"][0], abs=0.05)
    assert client.notifications == []


def test_a_trial_no_longer_held_is_one_notification_and_nothing_breaks(app):
    client = FakeClient()
    one_trial(app, client)
    stale = app.replay.chooser.value
    assert stale.startswith("1: ")
    person_sets(app.controls.task, "zigzag", client)
    assert app.session.wait_until(lambda s: s.task_label == "zigzag" and app.replay.chosen is None
                                  and tuple(app.replay.chooser.options) == ("no finished trial yet",), WAIT_S)
    person_sets(app.replay.chooser, stale, client)                    # a page that still shows the old list
    assert [t for t, _ in client.notifications] == ["Trial not held"]
    assert app.replay.chosen is None and app.replay.time_s is None
    assert app.replay.chooser.value == "no finished trial yet"
    frames = app.frames
    one_trial(app, client)                                            # serving on: zigzag's trial 1 is held
    assert app.session.wait_until(lambda s: app.frames > frames + 5, WAIT_S)
    assert app.replay.chosen == 1 and app.replay.chooser.value.startswith("1: ")
    assert len(client.notifications) == 1


def test_a_trial_from_before_a_move_is_recorded_with_the_environment_where_it_was(app, monkeypatch):
    client = FakeClient()
    one_trial(app, client)
    g = app.session.snapshot().scene.env_geoms["table"]
    before = app.session.snapshot().geom_positions["table"].copy()
    app.session.move_geom("table", before + [0.0, 0.0, -0.01])
    assert app.session.wait_until(lambda s: s.geom_positions["table"][2] == pytest.approx(before[2] - 0.01), WAIT_S)
    one_trial(app, client)
    person_sets(app.replay.chooser, next(o for o in app.replay.chooser.options if o.startswith("1: ")), client)
    scenes = []

    def seen(tape, scene, **kwargs):   # what the recording would draw; no need to draw it
        scenes.append(scene)
        raise RuntimeError("stop here")

    monkeypatch.setattr(record, "record", seen)
    person_clicks(app.replay.download_viser, client)
    assert np.allclose(scenes[0].model.geom_pos[g], before)                        # trial 1's table
    assert np.allclose(app.session.snapshot().scene.model.geom_pos[g], before + [0, 0, -0.01])   # moved since
    assert client.notifications == [("Recording failed", "trial 1: RuntimeError: stop here")]


def test_both_downloads_send_one_recording_made_ahead_while_idle(app):
    """The .html and .viser downloads are one recording; idle after a trial, the newest trial is
    recorded before anyone asks (so its download is sent at once)."""
    client = FakeClient()
    panel = app.replay
    one_trial(app, client)
    f = panel.chosen_trial()
    key = (f.index, id(f.series))
    assert app.session.wait_until(lambda s: panel.recordings.cached(key) is not None, WAIT_S)
    made = panel.recordings.made
    person_clicks(panel.download_html, client)
    person_clicks(panel.download_viser, client)
    assert panel.recordings.made == made                         # both from the one made ahead
    stem = replay.file_stem(app.session.snapshot().task.name, f.index)
    rec = panel.recordings.cached(key)
    assert client.downloads[f"{stem}.html"] == rec.html.encode() and client.downloads[f"{stem}.viser"] == rec.viser
