"""Contacts that are made and broken, along any normal (issue 27): a contact released by a
segment is no longer pressed on and the same surface is touched again elsewhere; a ramp's
contact is force-controlled along its own normal."""

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task, with_seed

RAMP_NORMAL = np.array([0.0, -0.34202, 0.93969])  # cc_viz/scenes/ramp.xml: tilted 20 degrees about x


@pytest.fixture(scope="module")
def lift_and_retouch():
    """4 trials, and of each (its record, the largest force [N] while lifted after the release and
    how many steps that was): read at once (the experiment keeps every 20th step of older trials)."""
    ex = Experiment(with_seed(load_task("lift_and_retouch"), 0))
    out = []
    for _ in range(4):
        r = ex.run_trial()
        s, (first, second) = r.series, r.contacts
        lifted = (s["t"] > first.released_s) & (s["t"] < second.time_s) & (s["p"][:, 2] > 0.04)
        out.append((r, float(np.abs(s["force"][lifted]).max(initial=0.0)), int(lifted.sum())))
    return ex, out


def test_a_released_contact_is_no_longer_pressed_and_the_surface_is_touched_again(lift_and_retouch):
    ex, trials = lift_and_retouch
    records = [r for r, _, _ in trials]
    lift_starts = sum(s.duration_s for s in ex.task.segments[:2])  # nominal: segment 3 releases "first"
    for r, lifted_force, lifted_steps in trials:
        assert r.status == "ok", r.status
        first, second = r.contacts
        assert first.detected and second.detected and first.surface == second.surface == "table"
        assert np.isfinite(first.released_s) and first.time_s < first.released_s < second.time_s
        assert np.isnan(second.released_s)                  # held to the end
        # Released, lifted and moving (tip centre above 4 cm), the tool presses on nothing (it used
        # to go on pressing 5 N down through the lift and slide to the second point).
        assert lifted_steps > 1500
        assert lifted_force < 0.5, lifted_force
        # The second contact is met where the table is (tip centre 1.5 cm above it), 15 cm away.
        np.testing.assert_allclose(second.measured_position_m, [0.45, 0.05, 0.015], atol=0.01)
    assert records[0].contacts[0].released_s == pytest.approx(lift_starts, abs=2.0)
    assert records[-1].completion_time_s < 0.8 * records[0].completion_time_s  # it learned both


def test_a_released_contact_is_in_the_summary(lift_and_retouch):
    ex, _ = lift_and_retouch
    c = ex.summary()["trials"][-1]["contacts"]
    assert c[0]["released_at_s"] is not None and c[1]["released_at_s"] is None
    np.testing.assert_allclose(c[0]["normal"], [0.0, 0.0, 1.0])


def test_a_ramp_is_pressed_along_its_own_normal():
    ex = Experiment(load_task("ramp"))
    records = ex.run(2)
    for r in records:
        assert r.status == "ok", r.status
        c = r.contacts[0]
        assert c.detected and c.surface == "ramp"
        np.testing.assert_allclose(c.normal, RAMP_NORMAL, atol=1e-4)
        last = r.series["force"][-300:]                      # the hold: 0.3 s
        along = -(last @ RAMP_NORMAL)                         # pressed into the ramp [N]
        tangential = np.linalg.norm(last + np.outer(along, RAMP_NORMAL), axis=1)
        assert abs(along.mean() - 5.0) < 0.3, along.mean()   # press_n = 5
        assert tangential.mean() < 0.5, tangential.mean()


def test_the_tool_turns_along_the_path_by_slerp_and_meets_the_table_tilted():
    """tilt: down onto the table turning 35 degrees about x, slide turning back upright. The
    orientation target is SLERP with the path position (R_d at every step on the geodesic between
    the segment's end orientations), the tool follows it within 1.5 degrees, meets the table at
    the tilt the path has there and ends upright."""
    ex = Experiment(with_seed(load_task("tilt"), 0))
    ex.run(1)
    tr = ex.new_trial()
    s, ee = tr.s, ex.scene.ee_site
    tilts, errors, off_geodesic = [], [], 0.0
    down = np.diag([1.0, -1.0, -1.0])
    while tr.step():
        R = ex.sim.data.site_xmat[ee].reshape(3, 3)
        tilts.append(np.degrees(np.arccos(np.clip(-R[2, 2], -1.0, 1.0))))
        errors.append(np.degrees(np.linalg.norm(pin_log3(s["R_d"] @ R.T))))
        # on the geodesic from straight down about world x (both segments turn about it)
        rel = down.T @ s["R_d"]
        off_geodesic = max(off_geodesic, abs(rel[0, 1]), abs(rel[0, 2]), abs(rel[1, 0]), abs(rel[2, 0]))
    r = tr.record()
    assert r.status == "ok", r.status
    c = r.contacts[0]
    assert c.detected and c.surface == "table"
    at = int(np.searchsorted(r.series["t"], c.time_s))
    assert 25.0 < tilts[at] < 35.5, tilts[at]          # P reaches 35 degrees 2 cm inside the table
    assert tilts[-1] < 1.0
    assert max(errors) < 1.5, max(errors)
    assert off_geodesic < 1e-9
    np.testing.assert_allclose(c.measured_position_m, [0.45, -0.05, 0.015], atol=0.005)


def pin_log3(R):
    import pinocchio as pin

    return pin.log3(R)
