"""The task generator (no physics): determinism, validity, truth vs the MJCF geometry, ranges,
moves, and the written TOML + XML round trip. Also the [[move]] table's validation."""

from __future__ import annotations

import functools
import time
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cc_viz.model.reach import reach_error
from cc_viz.model.robot import TIP_RADIUS_M
from cc_viz.task import generate as gen_mod, generated
from cc_viz.task.load import load_task, task_from_dict
from cc_viz.task.schema import TaskError

SEEDS = range(200)


@functools.cache
def gen(seed: int) -> generated.Generated:
    return gen_mod.generate(seed)


def boxes(mjcf: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Parse the XML ourselves: geom name -> (pos, half size)."""
    out = {}
    for g in ET.fromstring(mjcf).iter("geom"):
        if g.get("type") == "box":
            out[g.get("name")] = (np.array(g.get("pos").split(), float), np.array(g.get("size").split(), float))
    return out


def test_deterministic():
    a, b = gen_mod.generate(11), gen_mod.generate(11)
    assert a.toml == b.toml and a.mjcf == b.mjcf and a.truth == b.truth and a.task == b.task
    assert gen_mod.generate(12).toml != a.toml


def test_every_seed_validates_and_is_fast():
    t0 = time.perf_counter()
    for s in SEEDS:
        g = gen(s)
        assert g.task.name == f"generated_{s}" and g.task.seed == s
        assert [c.name for c in g.task.contacts] == [t.name for t in g.truth]
    assert (time.perf_counter() - t0) / len(SEEDS) < 0.5  # includes the IK reach checks of new points


def test_family_is_covered():
    n = {len(gen(s).truth) for s in SEEDS}
    supports = {gen(s).truth[0].surface for s in SEEDS}
    walls = {(t.axis, t.sign) for s in SEEDS for t in gen(s).truth[1:2]}
    assert n == {1, 2, 3} and supports == {"table", "platform"} and walls == {(0, -1), (0, 1), (1, -1), (1, 1)}


@pytest.mark.parametrize("seed", SEEDS)
def test_truth_matches_geometry(seed):
    g = gen(seed)
    geo = boxes(g.mjcf)
    for t, c in zip(g.truth, g.task.contacts):
        pos, size = geo[t.surface]
        face = pos[t.axis] - t.sign * size[t.axis]          # the face the approach meets
        assert t.coordinate_m == pytest.approx(face - t.sign * TIP_RADIUS_M, abs=1e-9)
        # The tip at the true point really meets that face: inside the face's extent, clear of the edges.
        p = np.array(t.point_m)
        assert p[t.axis] == t.coordinate_m
        for k in range(3):
            if k == 2 and t.axis != 2:  # a wall/stop on the support: the tip sits on the support, below its top
                assert pos[2] - size[2] < p[2] < pos[2] + size[2] - TIP_RADIUS_M
            elif k != t.axis:
                assert abs(p[k] - pos[k]) <= size[k] - TIP_RADIUS_M + 1e-9, (t.name, k)  # a stop: up to the wall
        # The segment that ends in this contact ends beyond the surface, and starts short of it.
        i = g.task.segment_index(c.name)
        start = g.task.start_position_m if i == 0 else g.task.segments[i - 1].position_m
        end = g.task.segments[i].position_m
        assert (end[t.axis] - t.coordinate_m) * t.sign > 0.005
        assert (start[t.axis] - t.coordinate_m) * t.sign < -0.05
    # Walls and stops stand on the support and are low, so the wrist passes over them.
    top = geo[g.truth[0].surface][0][2] + geo[g.truth[0].surface][1][2]
    for name in ("wall", "stop"):
        if name in geo:
            pos, size = geo[name]
            assert pos[2] - size[2] == pytest.approx(top) and 2 * size[2] <= 0.06 + 1e-12


@pytest.mark.parametrize("seed", SEEDS)
def test_guesses_targets_velocities(seed):
    g = gen(seed)
    for t, c in zip(g.truth, g.task.contacts):
        off = np.array(c.guess_m) - t.point_m
        assert 0.02 - 1e-3 <= np.linalg.norm(off) <= 0.12 + 1e-3
        assert np.linalg.norm(off / np.array(c.std_m)) <= 2.5 + 0.01  # truth inside the initial region
        assert all(0.03 <= s <= 0.08 for s in c.std_m)
        assert 4.0 <= c.target_force_n <= 15.0 and 0.03 <= c.approach_velocity_mps <= 0.06
        assert c.beta == 0.003


def test_guesses_both_short_and_beyond():
    sides = [np.sign((np.array(c.guess_m) - t.point_m)[t.axis]) * t.sign
             for s in SEEDS for t, c in zip(gen(s).truth, gen(s).task.contacts)]
    assert 0.3 < np.mean(np.array(sides) > 0) < 0.7


def test_about_a_quarter_move():
    moved = [s for s in SEEDS if gen(s).moved]
    assert 0.15 <= len(moved) / len(SEEDS) <= 0.35
    for s in moved:
        g = gen(s)
        before, after = g.truth_at(generated.MOVE_AFTER_TRIAL), g.truth_at(generated.MOVE_AFTER_TRIAL + 1)
        assert before == g.truth and g.truth_at(1) == g.truth
        changed = [(a, b) for a, b in zip(before, after) if a.coordinate_m != b.coordinate_m]
        assert len(changed) == 1  # one surface moves along its normal (what stands on it goes along)
        a, b = changed[0]
        assert 0.02 - 1e-9 <= abs(b.coordinate_m - a.coordinate_m) <= 0.05 + 1e-9
        shifts = {m.shift_m for m in g.task.moves}
        assert len(shifts) == 1 and all(m.after_trial == generated.MOVE_AFTER_TRIAL for m in g.task.moves)
        assert np.count_nonzero(next(iter(shifts))) == 1
        # Still feasible: the moved points are reachable with the tool pointing down, and a
        # platform stays above the table.
        for t in after:
            assert reach_error(t.point_m, g.task.orientation_wxyz) < 1e-4
        geo = boxes(g.mjcf)
        if "platform" in geo:
            dz = sum(m.shift_m[2] for m in g.task.moves if m.geom == "platform")
            assert geo["platform"][0][2] + geo["platform"][1][2] + dz > 0.005


def test_written_files_round_trip(tmp_path):
    for s in (0, 3, 5):
        g = gen(s)
        path = generated.write(g, tmp_path)
        assert path.read_text() == g.toml and (tmp_path / f"generated_{s}.xml").read_text() == g.mjcf
        t0 = time.perf_counter()
        loaded = load_task(path)
        assert time.perf_counter() - t0 < 1.0
        a, b = loaded.to_dict(), g.task.to_dict()
        assert loaded.environment_path == (tmp_path / f"generated_{s}.xml").resolve()
        a.pop("environment"), b.pop("environment")
        assert a == b and loaded.moves == g.task.moves


def test_rejects_bad_seed():
    with pytest.raises(ValueError):
        gen_mod.generate(-1)


# ----------------------------------------------------------------------------- [[move]] in task files
def move_task(moves) -> dict:
    d = load_task("three_contacts").to_dict()
    d["move"] = moves
    return d


def test_move_round_trips_and_defaults_to_none():
    assert load_task("three_contacts").moves == () and "move" not in load_task("three_contacts").to_dict()
    t = task_from_dict(move_task([{"after_trial": 2, "geom": "wall", "shift_m": [0, 0.03, 0]}]))
    assert t.moves[0].after_trial == 2 and t.moves[0].shift_m == (0.0, 0.03, 0.0)
    assert task_from_dict(t.to_dict()) == t


@pytest.mark.parametrize("move, field, words", [
    ({"after_trial": 0, "geom": "wall", "shift_m": [0, 0.03, 0]}, "move[0].after_trial", ">= 1"),
    ({"after_trial": 1.5, "geom": "wall", "shift_m": [0, 0.03, 0]}, "move[0].after_trial", "integer"),
    ({"after_trial": 3, "geom": "wal", "shift_m": [0, 0.03, 0]}, "move[0].geom", "did you mean 'wall'"),
    ({"after_trial": 3, "geom": "wall", "shift_m": [0, 3, 0]}, "move[0].shift_m", "at most"),
    ({"after_trial": 3, "geom": "wall", "shift_m": [0, float("nan"), 0]}, "move[0].shift_m", "finite"),
    ({"after_trial": 3, "geom": "wall", "shift": [0, 0.03, 0]}, "move[0].shift", "unknown field"),
])
def test_bad_moves_are_refused(move, field, words):
    with pytest.raises(TaskError) as e:
        task_from_dict(move_task([move]), "t.toml")
    assert len(e.value.problems) >= 1 and e.value.problems[0][0] == field and words in e.value.problems[0][1]


# ----------------------------------------------------------------------------- the benchmark's judge
def bench():
    import importlib.util
    import pathlib

    path = pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "bench_tasks.py"
    spec = importlib.util.spec_from_file_location("bench_tasks", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def perfect_summary(g: generated.Generated, n: int, times=None) -> dict:
    """A summary.json as a flawless run of n trials would write it."""
    trials = []
    for k in range(1, n + 1):
        contacts = []
        for t, c in zip(g.truth_at(k), g.task.contacts):
            contacts.append({"name": t.name, "detected": True, "surface": t.surface,
                             "measured_position_m": list(t.point_m), "impact_force_n": c.target_force_n + 0.5,
                             "target_force_n": c.target_force_n, "force_error_n": 0.5})
        trials.append({"index": k, "status": "ok", "completion_time_s": (times or [10.0] + [7.0] * n)[k - 1],
                       "contacts": contacts})
    filters = {t.name: {"mean": list(t.point_m)} for t in g.truth_at(n)}
    return {"trials": trials, "learned": {"filters": filters}, "runner": {}}


def test_judge_passes_a_perfect_run_and_names_each_failure():
    b, g = bench(), gen(1)  # two contacts, no move
    assert not g.moved
    assert b.evaluate(perfect_summary(g, 3), g)["success"]
    s = perfect_summary(g, 3)
    s["trials"][1]["contacts"][1]["measured_position_m"][g.truth[1].axis] += 0.015
    s["trials"][2]["contacts"][0]["force_error_n"] = 2.5
    for k in (1, 2):
        s["trials"][k]["status"] = f"aborted: torques saturated for {50 + k} ms"
    r = b.evaluate(s, g)
    assert not r["success"] and r["aborted_trials"] == 2 and r["repeated_failures"] == 1  # same status twice
    assert r["causes"] == ["last impact force > 2 N off (support)", "position > 1 cm off (wall)",
                           "trial aborted: torques saturated for # ms"]
    slow = perfect_summary(g, 3, times=[10.0, 9.0, 8.0])  # 20 % faster only
    assert b.evaluate(slow, g)["causes"] == ["completion time drop < 25 %"]


def test_judge_counts_the_trials_whose_final_hold_was_not_reached():
    b, g = bench(), gen(1)
    s = perfect_summary(g, 3)
    s["trials"][1]["status"] = "ok, hold short: wall 0.2 N of 5 N, 7.7 cm off"
    s["trials"][2]["status"] = ("aborted: the arm reached the edge of its workspace (task-space inertia above "
                                "100 kg), hold short: wall 2.5 N of 5 N, 7.3 cm off")
    r = b.evaluate(s, g)
    assert r["hold_short_trials"] == 2 and r["aborted_trials"] == 1 and not r["success"]
    assert b.aggregate([r, b.evaluate(perfect_summary(g, 3), g)])["hold_short_trials"] == 2


def test_judge_uses_the_moved_truth_after_the_move():
    b = bench()
    g = gen(next(s for s in SEEDS if gen(s).moved))
    n = generated.MOVE_AFTER_TRIAL + 2
    s = perfect_summary(g, n, times=[10.0, 7.0, 7.0, 9.0, 7.0])  # slower again after the move, then re-converged
    r = b.evaluate(s, g)
    assert r["success"] and r["reconverge_from_trial"] == generated.MOVE_AFTER_TRIAL + 1
    assert r["time_drop_to_trial"] == generated.MOVE_AFTER_TRIAL and r["time_drop"] == pytest.approx(0.3)
    drifting = perfect_summary(g, n, times=[10.0, 7.0, 7.0, 7.0, 7.5])  # 25 % down overall, but 7 % slower since
    assert b.evaluate(drifting, g)["causes"] == ["slower after the move"]
    # Moved away: every later trial travels farther, so only 20 % down overall, but 30 % before the move.
    farther = perfect_summary(g, n, times=[10.0, 7.0, 7.0, 9.0, 8.0])
    assert b.evaluate(farther, g)["success"]
    slow = perfect_summary(g, n, times=[10.0, 8.0, 8.0, 7.0, 7.0])  # 30 % down overall, only 20 % before the move
    assert b.evaluate(slow, g)["causes"] == ["completion time drop < 25 %"]
    s["learned"]["filters"] = {t.name: {"mean": list(t.point_m)} for t in g.truth}  # the belief never moved
    assert any(c.startswith("final belief > 1 cm off") for c in b.evaluate(s, g)["causes"])


@pytest.mark.parametrize("seed", range(0, 200, 7))
def test_sliding_resistance_stays_under_the_contact_threshold(seed):
    g = gen(seed)
    mu = {e.get("name"): float(e.get("friction").split()[0]) for e in ET.fromstring(g.mjcf).iter("geom")
          if e.get("friction")}
    resist = generated.PRESS_N * (mu[g.truth[0].surface] + mu.get("wall", 0.0))
    assert resist < g.task.controller.contact_threshold_n - 0.4  # margin for the sensor noise


def test_judge_says_where_a_25_percent_drop_is_out_of_reach():
    b, g = bench(), gen(1)
    slow = b.evaluate(perfect_summary(g, 3, times=[10.0, 9.0, 9.0]), g)       # 10 % down: fails
    fine = b.evaluate(perfect_summary(g, 3, times=[10.0, 7.0, 7.0]), g)
    reactive_near = b.evaluate(perfect_summary(g, 3, times=[8.5] * 3), g)      # never slows: 8.5 s
    reactive_far = b.evaluate(perfect_summary(g, 3, times=[6.0] * 3), g)
    slow2 = {**slow, "seed": 2}
    reactive_far["seed"] = 2
    tasks = [slow, fine, slow2]
    b.mark_attainable(tasks, [reactive_near, reactive_far])
    assert slow["time_drop_attainable"] is False and slow["time_drop_floor"] == pytest.approx(0.15)
    assert fine["time_drop_attainable"] is False  # same seed, same floor: 15 % is the most any run gets
    assert slow2["time_drop_attainable"] is True and slow2["time_drop_floor"] == pytest.approx(0.4)
    a = b.aggregate(tasks)
    assert a["success_rate"] == pytest.approx(1 / 3) and a["time_drop_unattainable"] == [1, 1]
    assert a["success_rate_where_attainable"] == 0.0  # seed 2 could drop 25 % and did not
    unmarked = b.evaluate(perfect_summary(g, 3, times=[10.0, 7.0, 7.0]), g)
    assert b.aggregate([unmarked])["success_rate_where_attainable"] is None  # reactive did not run


def test_a_fast_first_trial_after_a_move_is_judged_against_reactive():
    # A surface moved towards the tool: trial 4 meets it early at P's speed (fast), the next ones
    # slow down for it again. Re-converged when the overhead over reactive's time is as before.
    b = bench()
    g = gen(next(s for s in SEEDS if gen(s).moved))
    n = generated.MOVE_AFTER_TRIAL + 2
    reactive = b.evaluate(perfect_summary(g, n, times=[6.5, 6.5, 6.5, 5.0, 5.0]), g)
    ok = b.evaluate(perfect_summary(g, n, times=[10.0, 7.0, 7.0, 5.0, 5.5]), g)
    worse = b.evaluate(perfect_summary(g, n, times=[10.0, 7.0, 7.0, 5.0, 6.5]), g)
    assert ok["causes"] == worse["causes"] == ["slower after the move"]
    b.mark_attainable([ok, worse], [reactive])
    assert ok["success"] and ok["causes"] == [] and ok["overhead_before_after_move"] == pytest.approx((7 / 6.5, 1.1))
    assert not worse["success"] and worse["causes"] == ["slower after the move"]  # 1.3 > 1.05 x 1.077

