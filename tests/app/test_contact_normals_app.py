"""Issue 27 in the app, without a browser: each contact's normal is drawn (planned at the belief's
mean, then at the contact point once made, grey once broken), and the results say when each contact
was made and broken. One app for the module; each task of the three examples is chosen in turn."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from cc_viz.batch import args as cli_args
from cc_viz.model import scene as scene_mod
from cc_viz.task.load import load_task, task_from_dict
from cc_viz.viz import app as app_mod
from cc_viz.viz.path_model import PathModel
from cc_viz.viz.status_text import NOT_BROKEN, contacts_markdown, results_markdown

from test_app import WAIT_S, FakeClient, person_sets  # noqa: E402 - same directory

UP = (0.0, 0.0, 1.0)
RAMP = (0.0, -math.sin(math.radians(20.0)), math.cos(math.radians(20.0)))   # the 20-degree ramp's normal
#: task -> contact -> (its normal, broken by a segment of the task)
EXAMPLES = {"lift_and_retouch": {"first": (UP, True), "second": (UP, False)},
            "ramp": {"ramp": (RAMP, False)},
            "tilt": {"table": (UP, True)}}


@pytest.fixture(scope="module")
def app():
    a = app_mod.start(cli_args.Args(task="lift_and_retouch", port=0, low_poly=True), speed=math.inf)
    yield a
    a.stop()


def _arrow(handle) -> tuple[np.ndarray, np.ndarray]:
    """(start [m], unit direction) of a one-arrow node, and check its 8 cm length."""
    (start, end), = np.asarray(handle.points, float)
    assert np.linalg.norm(end - start) == pytest.approx(0.08, abs=1e-6)
    return start, (end - start) / np.linalg.norm(end - start)


def _choose(app, task: str) -> None:
    s = app.session
    if s.snapshot().task_label != task:
        s.select_task(task)
    assert s.wait_until(lambda snap: snap.task_label == task and app.shown_task_gen == snap.task_gen
                        and app._shown.get("params") is not None, WAIT_S)


@pytest.mark.parametrize("task", list(EXAMPLES))
def test_normals_are_drawn_and_the_results_say_when_contacts_were_made_and_broken(app, task):
    _choose(app, task)
    s, nodes = app.session, app.server.scene._handle_from_node_name
    expected = EXAMPLES[task]
    snap = s.snapshot()
    for name, (normal, _) in expected.items():    # before any trial: at the belief's mean, as planned
        planned, met = nodes[f"/contacts/{name}/normal"], nodes[f"/contacts/{name}/normal_at_contact"]
        assert planned.visible and not met.visible
        start, direction = _arrow(planned)
        np.testing.assert_allclose(start, snap.beliefs[name].mean, atol=1e-6)
        np.testing.assert_allclose(direction, normal, atol=1e-4)

    s.run(1)
    assert s.wait_until(lambda snap: len(snap.rows) == 1, WAIT_S) and s.wait_idle(WAIT_S)
    entry = s.experiment.trials[-1]
    assert entry.status == "ok"
    assert s.wait_until(lambda snap: all(app.normals[n].made and app.normals[n].released == broken   # drawn
                                         and nodes[f"/contacts/{n}/normal_at_contact"].visible
                                         and not nodes[f"/contacts/{n}/normal"].visible
                                         for n, (_, broken) in expected.items()), WAIT_S)
    for name, (normal, broken) in expected.items():   # made: at the contact point, the normal it used
        c = entry.contact(name)
        planned, met = nodes[f"/contacts/{name}/normal"], nodes[f"/contacts/{name}/normal_at_contact"]
        assert met.visible and not planned.visible
        start, direction = _arrow(met)
        np.testing.assert_allclose(start, c.contact_point_m, atol=1e-6)
        np.testing.assert_allclose(direction, normal, atol=1e-4)
        np.testing.assert_allclose(c.normal, normal, atol=1e-4)
        assert app.normals[name].released == broken
        assert tuple(met.colors) == (app.normals[name].RELEASED_RGB if broken else app.normals[name].met_color)
        assert c.detected_at_s > 0 and (c.released_at_s is not None) == broken
        if broken:
            assert c.released_at_s > c.detected_at_s

    table = results_markdown(s.snapshot()).split("**Contacts made and broken**")[1]
    for name, (_, broken) in expected.items():
        c = entry.contact(name)
        made, gone = f"{c.detected_at_s:.2f}", f"{c.released_at_s:.2f}" if broken else NOT_BROKEN
        assert f"| 1 | {name} | {made} | {gone} |" in table

    person_sets(app.controls.view.normals, False, FakeClient())     # View -> "Contact normals" off
    assert not any(app.normals[n].visible for n in expected)
    person_sets(app.controls.view.normals, True, FakeClient())
    assert all(app.normals[n].visible for n in expected)


def test_the_tool_is_see_through_while_a_held_contacts_normal_runs_up_it(app):
    _choose(app, "ramp")
    s = app.session
    if not s.snapshot().rows:
        s.run(1)
    assert s.wait_idle(WAIT_S)
    tool = [h for link in ("tool", "panda_hand") for h in app.view.link_nodes[link]]
    # (the view thread sets the flag, then the opacities: wait for both)
    see_through = lambda snap: app._normal_in_tool and all(h.opacity is not None and h.opacity < 1 for h in tool)  # noqa: E731
    assert s.wait_until(see_through, WAIT_S)                         # held on the ramp at the end
    s.reset_robot()                                                  # the tool far from it: opaque
    opaque = lambda snap: not app._normal_in_tool and all(h.opacity is None for h in tool)  # noqa: E731
    assert s.wait_idle(WAIT_S) and s.wait_until(opaque, WAIT_S)
    assert app.normals["ramp"].made                                  # still drawn where it was made


def test_the_contacts_table_has_one_value_per_cell_and_a_dash_for_kept_contacts():
    c = SimpleNamespace(name="a", detected=True, detected_at_s=1.234, released_at_s=2.5, normal=(0.0, -0.342, 0.9397))
    kept = SimpleNamespace(name="b", detected=True, detected_at_s=3.0, released_at_s=None, normal=(-1e-9, 0.0, 1.0))
    missed = SimpleNamespace(name="c", detected=False, detected_at_s=None, released_at_s=None, normal=None)
    rows = tuple(SimpleNamespace(index=i, contacts=(c, kept, missed)) for i in (1, 2, 3))  # as history.TrialEntry
    lines = contacts_markdown(rows, last=2).splitlines()
    assert lines[0] == "**Contacts made and broken** (last 2 trials)"
    assert lines[2] == "| # | contact | made\u00a0[s] | broken\u00a0[s] | normal |"
    assert lines[4:7] == ["| 2 | a | 1.23 | 2.50 | (0.00, -0.34, 0.94) |", "| 2 | b | 3.00 | — | (0.00, 0.00, 1.00) |",
                          "| 2 | c | not made | — | — |"]
    assert len(lines) == 10 and all(line.count("|") == 6 for line in lines[2:])


def test_a_ramp_without_a_normal_is_drawn_along_its_face_as_the_trial_presses():
    """ramp.toml without its `normal`: the planned arrow follows the ramp's face in the environment
    file (as the trial takes it), not the approach's world axis; three_contacts' are world axes."""
    d = load_task("ramp").to_dict()
    d["contact"][0].pop("normal")
    task = task_from_dict(d, "ramp without normal")
    scene = scene_mod.load_scene(task.environment_path, task.required_geoms)
    np.testing.assert_allclose(PathModel(task, scene).normals["ramp"], RAMP, atol=1e-5)
    np.testing.assert_allclose(PathModel(task).normals["ramp"], UP)     # no scene: the approach's axis
    three = load_task("three_contacts")
    normals = PathModel(three, scene_mod.load_scene(three.environment_path, three.required_geoms)).normals
    assert {n: v.tolist() for n, v in normals.items()} == {"table": [0.0, 0.0, 1.0], "wall": [0.0, -1.0, 0.0],
                                                          "obstacle": [-1.0, 0.0, 0.0]}
