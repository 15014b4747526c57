"""The browser app in-process, without a browser: controls exist, GUI callbacks drive the session.

A person's input is simulated the way viser delivers it: the handle's value is set (as viser does
on a client's update message) and the registered callbacks run with an event from a client.
"""

import asyncio
import json
import math
import socket
import urllib.request

import numpy as np
import pytest
import viser

from cc_viz.batch import args as cli_args
from cc_viz.belief import region
from cc_viz.control import policies
from cc_viz.model.truth import Truth
from cc_viz.trial import trial as trial_mod
from cc_viz.viz import app as app_mod

WAIT_S = 120.0


class FakeClient:
    """Stands in for a browser: records what the app sends to it."""

    client_id = 1

    def __init__(self):
        self.notifications: list[tuple[str, str]] = []
        self.downloads: dict[str, bytes] = {}

    def add_notification(self, title, body, **kwargs):
        self.notifications.append((title, body))

    def send_file_download(self, filename, content, chunk_size=0, save_immediately=False):
        self.downloads[filename] = content


def on_viser_loop(handle, coro_fn):
    """Run ``coro_fn()`` on the server's event loop, where viser handles a client's messages: the
    app sets controls there too, so a value stored here cannot be overwritten by the app's sync
    before the callback reads it (run in a loop of our own, it could be)."""
    loop = handle._impl.gui_api._event_loop
    if loop.is_running():
        return asyncio.run_coroutine_threadsafe(coro_fn(), loop).result(timeout=WAIT_S)
    return asyncio.run(coro_fn())


def person_sets(handle, value, client):
    async def deliver():
        handle._impl.value = value  # what viser does with a client's GuiUpdateMessage
        for cb in handle._impl.update_cb:
            await cb(viser.GuiEvent(client, client.client_id, handle))
    on_viser_loop(handle, deliver)


def person_clicks(button, client):
    """A page's click, for async callbacks as well as plain (thread-pool) ones."""
    for cb in button._impl.click_cb if hasattr(button._impl, "click_cb") else button._impl.update_cb:
        out = cb(viser.GuiEvent(client, client.client_id, button))
        if asyncio.iscoroutine(out):
            on_viser_loop(button, lambda out=out: out)


@pytest.fixture
def app():
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    yield a
    a.stop()


def _wait_frame(app, predicate):
    """Wait until the view thread has drawn a state for which predicate() holds."""
    return app.session.wait_until(lambda s: predicate(), WAIT_S)


def test_every_control_exists(app):
    c = app.controls
    for name in ("status", "progress", "trials", "run_n", "run_one", "pause", "step", "reset_robot",
                 "reset_learning", "speed", "controller", "export_json", "export_csv", "task", "confidence",
                 "lam", "results"):
        assert getattr(c, name) is not None, name
    assert set(c.task.options) >= {"approach", "zigzag", "three_contacts"}
    assert c.task.value == "approach"
    assert set(c.controller.options) == set(policies.CONTROLLERS)
    assert "1x" in c.speed.options and "max" in c.speed.options
    assert list(c.contacts) == ["table"] and list(app.gizmos) == ["table"] and list(app.beliefs) == ["table"]
    guess = app.session.accepted_task.contact("table").guess_m
    np.testing.assert_allclose(app.gizmos["table"].position, guess)
    np.testing.assert_allclose(c.contacts["table"].guess.value, guess)
    assert c.lam.content.startswith(f"λ = **{region.confidence_to_lambda(0.95):.3f}**")
    # The region ellipsoid is drawn from the belief: semi-axes^2 = lambda * eigenvalues of Sigma.
    b = app.session.snapshot().beliefs["table"]
    lam = app.session.snapshot().lam
    np.testing.assert_allclose(sorted(np.square(app.beliefs["table"].ellipsoid.scale)),
                               sorted(lam * np.linalg.eigvalsh(b.cov)), rtol=1e-6)
    assert app.path.path.points.shape[0] > 100 and app.path.markers[0] is not None


def test_a_trial_run_from_the_gui_fills_the_table_and_the_plots(app):
    client = FakeClient()
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_idle(WAIT_S)
    assert _wait_frame(app, lambda: app.learning_plots.n == 1 and "| 1 | ok |" in app.controls.results.content)
    row = app.session.snapshot().rows[0]
    assert row.status == "ok" and row.contacts[0].detected
    assert f"{row.completion_time_s:.2f}" in app.controls.results.content
    # Current-trial charts show the whole finished trial (downsampled), across-trial charts one trial.
    assert _wait_frame(app, lambda: abs(app.trial_plots.speed.data[0][-1] - row.completion_time_s) < 2e-3
                       and len(app.trial_plots.alpha.data[1]) > 2)  # (a frame may be between its charts)
    t, v_nominal, v_plan, v = app.trial_plots.speed.data
    assert 1000 < len(t) <= 1500
    assert v.max() > 0.05 and app.trial_plots.alpha.data[1].max() == 1.0
    assert app.learning_plots.impact.data[1][0] == pytest.approx(row.contacts[0].impact_force_n)
    assert app.learning_plots.time.data[1][0] == pytest.approx(row.completion_time_s)
    assert len(app.beliefs["table"].true_points) == 1
    assert not client.notifications

    person_clicks(app.controls.export_json, client)
    person_clicks(app.controls.export_csv, client)
    summary = json.loads(client.downloads["summary.json"])
    assert summary["task"] == "approach" and len(summary["trials"]) == 1
    assert summary["trials"][0]["completion_time_s"] == pytest.approx(row.completion_time_s)
    assert client.downloads["trials.csv"].decode().count("\n") == 2


def test_invalid_gui_values_are_refused_with_a_notification(app):
    client = FakeClient()
    lam0 = app.session.snapshot().lam
    for bad in (float("nan"), 1.5, 0.1):
        person_sets(app.controls.confidence, bad, client)
    assert len(client.notifications) == 3 and all(t == "Confidence refused" for t, _ in client.notifications)
    assert "confidence" in client.notifications[0][1]
    assert app.controls.confidence.value == pytest.approx(0.95)   # set back
    person_sets(app.controls.contacts["table"].std, (0.01, float("nan"), 0.01), client)
    person_sets(app.controls.contacts["table"].force, -3.0, client)
    person_sets(app.controls.trials, 0, client)
    person_sets(app.controls.task, "../../../etc/passwd", client)
    assert len(client.notifications) == 7
    assert app.controls.task.value == "approach" and app.controls.trials.value == 5
    assert app.controls.contacts["table"].force.value == app.session.accepted_task.contact("table").target_force_n
    assert app.session.posted == 0 and app.session.snapshot().lam == lam0

    person_sets(app.controls.confidence, 0.8, client)              # a valid one goes through
    assert app.session.wait_idle(WAIT_S)
    assert app.session.experiment.settings.lam == pytest.approx(region.confidence_to_lambda(0.8))
    assert _wait_frame(app, lambda: f"{region.confidence_to_lambda(0.8):.3f}" in app.controls.lam.content)


def test_an_exception_in_a_trial_is_shown_and_the_server_keeps_serving(app, monkeypatch):
    real = trial_mod.Trial.advance  # what the session calls to step a trial

    def broken(self, n):
        if self.t > 0.1:
            raise RuntimeError("forced failure")
        return real(self, n)

    monkeypatch.setattr(trial_mod.Trial, "advance", broken)
    person_clicks(app.controls.run_one, FakeClient())
    assert app.session.wait_idle(WAIT_S)
    assert _wait_frame(app, lambda: any("forced failure" in n.body for n in app.notices_shown))
    assert app.notices_shown[-1].level == "error"
    assert urllib.request.urlopen(f"http://127.0.0.1:{app.port}", timeout=10).status == 200
    monkeypatch.setattr(trial_mod.Trial, "advance", real)
    person_clicks(app.controls.run_one, FakeClient())
    assert app.session.wait_idle(WAIT_S)
    assert [r.status for r in app.session.snapshot().rows] == ["error: RuntimeError: forced failure", "ok"]
    client = FakeClient()
    person_clicks(app.controls.export_json, client)  # the failed trial is exported too, not hidden
    assert [t["status"] for t in json.loads(client.downloads["summary.json"])["trials"]] == [
        "error: RuntimeError: forced failure", "ok"]


def test_switching_the_task_rebuilds_the_scene_and_controls(app):
    person_sets(app.controls.task, "three_contacts", FakeClient())
    assert app.session.wait_idle(WAIT_S)
    gen = app.session.snapshot().task_gen
    assert _wait_frame(app, lambda: app.shown_task_gen == gen)
    assert list(app.gizmos) == ["table", "wall", "obstacle"]
    assert list(app.controls.contacts) == ["table", "wall", "obstacle"]
    assert {"wall", "obstacle"} <= set(app.view.env_nodes)
    assert len(app.path.markers) == 3


def test_stopping_frees_the_port():
    a = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True), speed=math.inf)
    port = a.port
    a.stop()
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", port))


def test_run_trials_runs_the_number_set_and_reset_learning_starts_over(app):
    client = FakeClient()
    person_sets(app.controls.trials, 2, client)
    person_clicks(app.controls.run_n, client)
    assert app.session.wait_idle(WAIT_S)
    s = app.session.snapshot()
    assert [r.status for r in s.rows] == ["ok", "ok"]
    task = app.session.accepted_task
    prior = task.contact("table")
    assert s.beliefs["table"].std.max() < 0.2 * max(prior.std_m)             # learned (Q keeps ~3 mm) ...
    assert s.approach_velocity["table"] != prior.approach_velocity_mps
    assert app.session.experiment.forward_model.models
    person_clicks(app.controls.reset_learning, client)
    assert app.session.wait_idle(WAIT_S)
    s = app.session.snapshot()
    np.testing.assert_array_equal(s.beliefs["table"].mean, prior.guess_m)   # ... and forgotten
    np.testing.assert_allclose(s.beliefs["table"].std, prior.std_m)
    assert s.approach_velocity["table"] == prior.approach_velocity_mps
    assert not app.session.experiment.forward_model.models
    assert len(s.rows) == 2                                                 # the history is kept
    assert [t for t, _ in client.notifications] == ["Learning reset"]


def test_pause_step_and_reset_robot_from_the_gui(app):
    client = FakeClient()
    person_clicks(app.controls.pause, client)
    assert app.session.wait_idle(WAIT_S) and app.session.snapshot().paused
    person_clicks(app.controls.step, client)        # idle and paused: starts a trial, 25 steps of it
    assert app.session.wait_until(lambda s: s.trial is not None and s.trial.k == 25, WAIT_S)
    person_clicks(app.controls.step, client)
    assert app.session.wait_until(lambda s: s.trial is not None and s.trial.k == 50, WAIT_S)
    assert app.session.snapshot().trial.t == pytest.approx(0.05)
    person_clicks(app.controls.reset_robot, client)
    assert app.session.wait_idle(WAIT_S)
    s = app.session.snapshot()
    assert s.trial is None and s.rows == () and app.session.experiment.sim.time == 0.0
    np.testing.assert_allclose(Truth(app.session.experiment.sim).joint_state()[0], app.session.experiment.q_start)
    assert not client.notifications


def test_speed_and_controller_from_the_gui(app):
    client = FakeClient()
    person_sets(app.controls.speed, "1x", client)
    assert app.session.wait_idle(WAIT_S) and app.session.snapshot().speed == 1.0
    person_sets(app.controls.speed, "max", client)
    assert app.session.wait_idle(WAIT_S) and math.isinf(app.session.snapshot().speed)
    person_sets(app.controls.controller, "reactive", client)
    assert app.session.wait_idle(WAIT_S)
    assert app.session.experiment.controller == "reactive"
    person_clicks(app.controls.run_one, client)
    assert app.session.wait_idle(WAIT_S)
    row = app.session.snapshot().rows[-1]
    assert row.controller == "reactive" and row.status == "ok"
    assert app.session.snapshot().approach_velocity["table"] == app.session.accepted_task.contact(
        "table").approach_velocity_mps                                      # reactive learns nothing
    assert not client.notifications


def test_valid_contact_edits_from_the_gui_change_the_task_and_the_belief(app):
    client = FakeClient()
    cc = app.controls.contacts["table"]
    person_sets(cc.guess, (0.46, 0.01, 0.05), client)
    person_sets(cc.std, (0.01, 0.02, 0.03), client)
    person_sets(cc.force, 12.0, client)
    person_sets(cc.beta, 0.002, client)
    assert app.session.wait_idle(WAIT_S)
    assert not client.notifications
    c = app.session.experiment.task.contact("table")
    assert (c.guess_m, tuple(c.std_m), c.target_force_n, c.beta) == ((0.46, 0.01, 0.05), (0.01, 0.02, 0.03), 12.0, 0.002)
    b = app.session.snapshot().beliefs["table"]
    np.testing.assert_allclose(b.mean, [0.46, 0.01, 0.05])
    np.testing.assert_allclose(b.std, [0.01, 0.02, 0.03])
    assert _wait_frame(app, lambda: np.allclose(app.gizmos["table"].position, [0.46, 0.01, 0.05]))
    assert _wait_frame(app, lambda: np.allclose(sorted(np.square(app.beliefs["table"].ellipsoid.scale)),
                                                sorted(app.session.snapshot().lam * np.array([1e-4, 4e-4, 9e-4]))))
    person_clicks(app.controls.run_one, client)   # the next trial plans with the edited values
    assert app.session.wait_idle(WAIT_S)
    t = app.session.experiment.trials[-1].contacts[0]
    assert t.target_force_n == 12.0 and t.belief_mean_m == (0.46, 0.01, 0.05)
