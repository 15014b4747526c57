"""The typed history writes back exactly the summary entry it was read from (key order too)."""

import csv
import io
import json

import pytest

from cc_viz.learning.history import ContactEntry, ContactOutcome, TrialEntry, trials_csv


def contact(name, detected, learned):
    d = {"name": name, "detected": detected, "surface": "table" if detected else None,
         "true_position_m": [0.4, 0.0, 0.02] if detected else None,
         "measured_position_m": [0.401, 0.0, 0.021] if detected else None, "contact_point_m": None,
         "prediction_error_m": 0.003 if detected else None, "belief_mean_m": [0.4, 0.0, 0.05],
         "belief_std_m": [0.01, 0.02, 0.03], "impact_force_n": 11.5 if detected else None, "target_force_n": 10,
         "force_error_n": 1.5 if detected else None, "approach_velocity_mps": 0.05, "entered_region": detected,
         "detected_at_s": 1.25 if detected else None, "touch_at_s": None, "touch_velocity_mps": None,
         "outside_gate": False, "peak_force_n": 12.0, "reflex": name == "wall",
         "rejected_detections": [{"time_s": 0.5, "reason": "outside the gate"}]}
    return {**d, **learned}


SUMMARY = {
    "index": 1, "status": "aborted: a contact was missed", "controller": "framework", "completion_time_s": 3.5,
    "transition_time_s": 0.4, "tracking_error_m": 0.002, "timeline_error_m": float("nan"),
    "peak_acceleration_mps2": 1.0, "peak_jerk_mps3": 30.0, "peak_force_n": 12.0,
    "region_entries": [{"contact": "table", "time_s": 1.0}],
    "contacts": [
        contact("table", True, {"belief_update": "fused", "measurement_std_m": 0.001, "pair": [0.049, 11.5],
                                "velocity_rule": "update", "next_approach_velocity_mps": 0.047}),
        contact("wall", True, {"belief_update": "widened", "measurement_std_m": 0.002, "pair": None,
                               "velocity_rule": "kept", "next_approach_velocity_mps": 0.05}),
        contact("obstacle", False, {"belief_update": "missed", "velocity_rule": "lowered (trial failed)",
                                    "next_approach_velocity_mps": 0.025}),
        contact("shelf", False, {}),   # a baseline's trial: nothing learned
    ],
    "paper": {"task_time_s": 4.0, "contacts": []},
}


_HOLD = {"hold_force_n": 5.2, "hold_target_n": 5.0, "hold_error_m": -0.0021}  # the table's final hold
for _c in SUMMARY["contacts"]:  # the fields of contacts that end and of the hold, in the order an entry writes them
    _keys = list(_c)
    _at = _keys.index("rejected_detections")
    _c.update(released_at_s=None, normal=None, measured_normal=None,
              **{k: v if _c["name"] == "table" else None for k, v in _HOLD.items()})
    _new = {k: _c[k] for k in _keys[:_at] + ["released_at_s", "normal", "measured_normal", *_HOLD] + _keys[_at:]}
    _c.clear()
    _c.update(_new)


def test_an_entry_read_back_writes_the_same_json_text():
    entry = TrialEntry.from_dict(json.loads(json.dumps(SUMMARY)), "reactive")
    assert json.dumps(entry.to_dict(), indent=1) == json.dumps(SUMMARY, indent=1)
    table, wall, obstacle, shelf = entry.contacts
    assert table.learned == ContactOutcome("fused", "update", 0.047, 0.001, (0.049, 11.5))
    assert wall.learned.measured and wall.learned.pair is None
    assert not obstacle.learned.measured and obstacle.learned.belief_update == "missed"
    assert shelf.learned is None and entry.contact("shelf") is shelf and entry.contact("nope") is None
    assert table.true_position_m == (0.4, 0.0, 0.02) and table.rejected_detections == ((0.5, "outside the gate"),)
    assert (table.hold_force_n, table.hold_target_n, table.hold_error_m) == (5.2, 5.0, -0.0021)
    assert wall.hold_force_n is None and wall.hold_error_m is None


def test_an_entry_saved_before_the_touch_reflex_reads_as_met_without_it():
    d = json.loads(json.dumps(SUMMARY))
    for c in d["contacts"]:
        del c["reflex"]
    entry = TrialEntry.from_dict(d, "framework")
    assert not any(c.reflex for c in entry.contacts)
    assert TrialEntry.from_dict(SUMMARY, "framework").contact("wall").reflex


def test_an_entry_saved_before_the_hold_was_judged_reads_as_not_held():
    d = json.loads(json.dumps(SUMMARY))
    for c in d["contacts"]:
        for k in _HOLD:
            del c[k]
    entry = TrialEntry.from_dict(d, "framework")
    assert all(c.hold_force_n is None and c.hold_target_n is None and c.hold_error_m is None for c in entry.contacts)


def test_an_entry_saved_without_its_controller_takes_the_runs():
    d = {k: v for k, v in SUMMARY.items() if k != "controller"}
    assert TrialEntry.from_dict(d, "cautious").controller == "cautious"


def test_a_malformed_entry_raises_naming_the_missing_key():
    bad = json.loads(json.dumps(SUMMARY))
    del bad["contacts"][1]["surface"]
    with pytest.raises(KeyError, match="surface"):
        TrialEntry.from_dict(bad, "framework")


def test_csv_rows_per_trial_and_contact():
    rows = trials_csv([TrialEntry.from_dict(SUMMARY, "framework")]).splitlines()
    assert rows[0].startswith("trial,status,completion_time_s")
    assert rows[1] == ("1,aborted: a contact was missed,3.500,0.400,0.00200,1.000,30.00,table,True,0.0030,0.0300,11.50,"
                       "10,0.0500,nan,1.250,,,,")   # made at 1.25 s, not broken, no normal (saved before normals)
    assert rows[3] == "1,aborted: a contact was missed,3.500,0.400,0.00200,1.000,30.00,obstacle,False,,0.0300,,10,0.0500,nan,,,,,"
    assert len(rows) == 5


def test_csv_carries_when_each_contact_was_made_and_broken_and_its_normal():
    d = json.loads(json.dumps(SUMMARY))
    d["contacts"][0].update(released_at_s=2.5, normal=[0.0, -0.34202, 0.93969])
    rows = list(csv.DictReader(io.StringIO(trials_csv([TrialEntry.from_dict(d, "framework")]))))
    assert [(r["contact"], r["detected_at_s"], r["released_at_s"]) for r in rows] == [
        ("table", "1.250", "2.500"), ("wall", "1.250", ""), ("obstacle", "", ""), ("shelf", "", "")]
    assert [rows[0][f"normal_{a}"] for a in "xyz"] == ["0.00000", "-0.34202", "0.93969"]
