"""Task files: built-ins load and make geometric sense, round trips, and every kind of bad input
gives a TaskError line naming the file and the field."""

import copy
import dataclasses
import json
import math
import pathlib
import tomllib

import numpy as np
import pytest

from cc_viz.belief import region
from cc_viz.control import controller
from cc_viz.model import reach
from cc_viz.model import robot, scene
from cc_viz.planning import trajectory
from cc_viz.task import checker, schema
from cc_viz.task import load as task
from cc_viz.task.load import load_task, task_from_dict
from cc_viz.task.schema import TaskError

BUILTINS = ("zigzag", "approach", "three_contacts")


@pytest.fixture(scope="module")
def tasks() -> dict[str, schema.Task]:
    return {n: load_task(n) for n in BUILTINS}


@pytest.fixture
def zigzag_dict(tasks) -> dict:
    return copy.deepcopy(tasks["zigzag"].to_dict())


def problems_of(data: dict, source: str = "bad.toml") -> TaskError:
    with pytest.raises(TaskError) as info:
        task_from_dict(data, source=source)
    return info.value


# ----------------------------------------------------------------------------- built-ins
def test_builtin_tasks_lists_every_toml():
    names = task.builtin_tasks()
    assert set(BUILTINS) <= set(names)
    assert names == sorted(p.stem for p in scene.SCENES_DIR.glob("*.toml"))


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_loads(tasks, name):
    t = tasks[name]
    assert t.name == name
    assert t.environment_path.is_file()
    assert pathlib.Path(t.source) == scene.SCENES_DIR / f"{name}.toml"
    assert t.orientation_wxyz == (0.0, 1.0, 0.0, 0.0)
    np.testing.assert_allclose(t.rotation, np.diag([1.0, -1.0, -1.0]), atol=1e-15)
    assert t.lam == pytest.approx(7.814727903, rel=1e-9)
    assert t.duration_s < t.controller.timeout_s
    # Every contact ends exactly one segment.
    assert sorted(s.contact for s in t.segments if s.contact) == sorted(t.contact_names)


@pytest.mark.parametrize("name", BUILTINS)
def test_builtin_file_lists_every_field(name):
    """Each built-in file documents every field by listing it (the defaults are in comments)."""
    raw = tomllib.loads((scene.SCENES_DIR / f"{name}.toml").read_text())
    assert set(raw) == {"name", "environment", "seed", "start_position_m", "orientation_wxyz", "noise",
                        "controller", "segment", "contact"}
    assert set(raw["noise"]) == {f.name for f in dataclasses.fields(schema.Noise)}
    assert set(raw["controller"]) == {f.name for f in dataclasses.fields(schema.ControllerSettings)}
    for seg in raw["segment"]:
        assert set(seg) >= {"position_m", "duration_s", "force_axes", "force_n"}
    for c in raw["contact"]:
        assert set(c) == {"name", "surface", "guess_m", "std_m", "target_force_n", "approach_velocity_mps", "beta",
                          "measurement_std_m", "process_std_m"}


def test_builtin_defaults_match_the_code(tasks):
    """The built-ins use the documented defaults; the defaults match the controller module's."""
    for t in tasks.values():
        assert t.noise == schema.Noise()
        assert t.controller == schema.ControllerSettings()
    t = tasks["zigzag"]
    assert t.controller.impedance == controller.Impedance()
    assert t.controller.transition_impedance == controller.TRANSITION_IMPEDANCE


def _touch_height(surface_z: float = 0.0) -> float:
    return surface_z + robot.TIP_RADIUS_M


def test_zigzag_geometry(tasks):
    t = tasks["zigzag"]
    z = [s.position_m[2] for s in t.segments]
    assert z[:3] == [0.10, 0.20, -0.005]
    assert t.segments[2].contact == "table" and t.segments[2].position_m[2] < _touch_height()
    assert t.segments[3].force_axes == ("z",) and t.segments[3].force_n == (0.0, 0.0, -5.0)
    assert t.duration_s == pytest.approx(7.0, abs=0.5)
    belief = t.contact("table").belief()
    # The initial region contains the first valley and the true contact but not the start.
    assert region.in_region(t.segments[0].position_m, belief, t.lam)
    assert region.in_region([0.45, 0.0, _touch_height()], belief, t.lam)
    assert not region.in_region(t.start_position_m, belief, t.lam)
    assert math.sqrt(t.lam) * 0.05 == pytest.approx(0.1398, abs=1e-4)


def test_approach_geometry(tasks):
    t = tasks["approach"]
    assert t.start_position_m == (0.45, 0.0, 0.25)
    s0, s1 = t.segments
    assert s0.position_m[2] < _touch_height() and s0.duration_s == 2.5 and s0.contact == "table"
    assert s1.duration_s == 0.5 and s1.force_n == (0.0, 0.0, -5.0)
    c = t.contact("table")
    assert (c.target_force_n, c.approach_velocity_mps, c.beta) == (10.0, 0.1, 0.003)
    assert region.in_region([0.45, 0.0, _touch_height()], c.belief(), t.lam)


def test_three_contacts_geometry(tasks):
    t = tasks["three_contacts"]
    seg = {s.contact: s for s in t.segments if s.contact}
    # Each contact segment ends beyond the surface it should hit (table z = 0, wall face y = 0.25,
    # obstacle face x = 0.70; the tip centre touches at 0.015 before them).
    assert seg["table"].position_m[2] < _touch_height(0.0)
    assert seg["wall"].position_m[1] > 0.25 - robot.TIP_RADIUS_M
    assert seg["obstacle"].position_m[0] > 0.70 - robot.TIP_RADIUS_M
    assert t.segments[2].force_axes == ("y", "z") and t.segments[2].force_n == (0.0, 5.0, -5.0)
    assert t.segments[3].force_axes == ("x", "y", "z")
    assert 8.0 <= t.duration_s <= 9.0
    true = {"table": (0.45, 0.0, 0.015), "wall": (0.45, 0.235, 0.015), "obstacle": (0.685, 0.235, 0.015)}
    main_axis = {"table": 2, "wall": 1, "obstacle": 0}
    for name, p in true.items():
        c = t.contact(name)
        err = np.subtract(c.guess_m, p)
        assert 0.085 <= abs(err[main_axis[name]]) <= 0.11  # badly wrong, like the paper's Table 2
        assert region.in_region(p, c.belief(), t.lam)  # but the truth is inside the region
        assert (c.target_force_n, c.approach_velocity_mps) == (8.0, 0.05)
    assert set(t.required_geoms) == {"table", "wall", "obstacle"}


def test_waypoints_and_trajectory(tasks):
    t = tasks["three_contacts"]
    wps = t.waypoints()
    assert len(wps) == 4 and all(isinstance(w, trajectory.Waypoint) for w in wps)
    assert wps[2].force_axes.tolist() == [False, True, True]
    np.testing.assert_array_equal(wps[3].target_force_n, [5.0, 5.0, -5.0])
    traj = t.trajectory(dt=0.01)
    assert traj.duration == pytest.approx(t.duration_s)
    np.testing.assert_allclose(traj.position[0], t.start_position_m)
    np.testing.assert_allclose(traj.position[-1], t.segments[-1].position_m)


def test_contact_helpers(tasks):
    t = tasks["three_contacts"]
    c = t.contact("wall")
    np.testing.assert_allclose(c.cov_m2, np.diag(np.square(c.std_m)))
    f = c.make_filter()
    np.testing.assert_allclose(f.belief.mean, c.guess_m)
    np.testing.assert_allclose(f.R, c.measurement_std_m**2 * np.eye(3))
    assert t.segment_index("obstacle") == 2
    with pytest.raises(KeyError, match="floor"):
        t.contact("floor")


def test_task_is_frozen(tasks):
    with pytest.raises(dataclasses.FrozenInstanceError):
        tasks["zigzag"].seed = 3


# ----------------------------------------------------------------------------- round trips
@pytest.mark.parametrize("name", BUILTINS)
def test_round_trip(tasks, name):
    t = tasks[name]
    d = t.to_dict()
    assert task_from_dict(d, source="gui") == t
    assert task_from_dict(json.loads(json.dumps(d))) == t
    assert task_from_dict(d).to_dict() == d


def test_round_trip_cov_and_user_environment(tmp_path, zigzag_dict):
    env = tmp_path / "my_table.xml"
    env.write_text((scene.SCENES_DIR / "table.xml").read_text())
    data = zigzag_dict
    data["environment"] = "my_table.xml"
    data["orientation_wxyz"] = [0.0, 1.004, 0.0, 0.0]  # unit-ish: normalised
    c = data["contact"][0]
    del c["std_m"]
    c["cov_m2"] = [[0.0025, 0.0004, 0.0], [0.0004, 0.0025, 0.0], [0.0, 0.0, 0.0016]]
    path = tmp_path / "mine.toml"
    path.write_text(_to_toml(data))
    t = load_task(path)
    assert t.environment_path == env.resolve()
    assert t.orientation_wxyz == (0.0, 1.0, 0.0, 0.0)
    assert t.contact("table").std_m is None and t.contact("table").cov_m2[0][1] == 0.0004
    d = t.to_dict()
    assert d["environment"] == str(env.resolve())  # not findable from scenes/: absolute
    assert "std_m" not in d["contact"][0]
    assert task_from_dict(d) == t


def test_minimal_task_gets_defaults():
    data = {"name": "mini", "environment": "table.xml", "start_position_m": [0.45, 0.0, 0.3],
            "segment": [{"position_m": [0.45, 0.0, 0.2], "duration_s": 1}]}
    t = task_from_dict(data)
    assert t.seed == 0 and t.contacts == () and t.noise == schema.Noise()
    assert t.controller == schema.ControllerSettings()
    assert t.segments[0] == schema.Segment(position_m=(0.45, 0.0, 0.2), duration_s=1.0)
    assert isinstance(t.segments[0].duration_s, float)
    assert task_from_dict(t.to_dict()) == t


# ----------------------------------------------------------------------------- bad input
def _set(path: str, value):
    """A mutation: set data[a][b]... (ints index lists); value checker.MISSING deletes."""
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]

    def mutate(d):
        for k in keys[:-1]:
            d = d[k]
        if value is checker.MISSING:
            del d[keys[-1]]
        else:
            d[keys[-1]] = value

    return mutate


def _use_cov(cov):
    """A mutation: contact[0] gives cov_m2 instead of std_m."""

    def mutate(d):
        del d["contact"][0]["std_m"]
        d["contact"][0]["cov_m2"] = cov

    return mutate


DEL = checker.MISSING
NAN, INF = float("nan"), float("inf")

BAD = {
    "missing top-level field": (_set("name", DEL), "name", "missing"),
    "missing segment field": (_set("segment.0.duration_s", DEL), "segment[0].duration_s", "missing"),
    "missing contact field": (_set("contact.0.beta", DEL), "contact[0].beta", "missing"),
    "extra field with hint": (_set("controller.stifness", [1.0] * 6), "controller.stifness",
                              "unknown field (did you mean 'stiffness'?)"),
    "extra top-level field": (_set("segments", []), "segments", "did you mean 'segment'?"),
    "extra field without hint": (_set("noise.banana", 1), "noise.banana", "allowed fields: ft_force_n"),
    "string where number": (_set("segment.1.duration_s", "2"), "segment[1].duration_s",
                            'must be a finite number > 0 [s], got "2"'),
    "bool where number": (_set("controller.damping_ratio", True), "controller.damping_ratio", "got true"),
    "bool in a vector": (_set("start_position_m", [0.45, False, 0.3]), "start_position_m", "got [0.45, false, 0.3]"),
    "number where string": (_set("contact.0.surface", 3), "contact[0].surface", "must be a non-empty string"),
    "table where number": (_set("noise", 3), "noise", "must be a table"),
    "short vector": (_set("segment.0.position_m", [0.4, 0.0]), "segment[0].position_m", "must be 3 finite numbers"),
    "NaN": (_set("start_position_m", [NAN, 0.0, 0.3]), "start_position_m", "got [nan, 0.0, 0.3]"),
    "NaN scalar": (_set("controller.transition_time_s", NAN), "controller.transition_time_s", "got nan"),
    "inf": (_set("noise.ft_force_n", INF), "noise.ft_force_n", "got inf"),
    "inf in cov": (_set("contact.0.std_m", [0.05, INF, 0.05]), "contact[0].std_m", "positive finite"),
    "zero duration": (_set("segment.0.duration_s", 0), "segment[0].duration_s", "> 0"),
    "negative duration": (_set("segment.3.duration_s", -1.0), "segment[3].duration_s", "got -1.0"),
    "unreachable waypoint": (_set("segment.1.position_m", [1.5, 0.0, 0.2]), "segment[1].position_m",
                             "outside the Panda's reachable workspace"),
    "unreachable start": (_set("start_position_m", [0.0, 0.0, 1.2]), "start_position_m", "reachable workspace"),
    "guess outside workspace": (_set("contact.0.guess_m", [0.45, 0.0, -0.3]), "contact[0].guess_m",
                                "outside the workspace box x in [-0.2, 1.0], y in [-0.8, 0.8], z in [-0.1, 1.0]"),
    "negative std": (_set("contact.0.std_m", [0.1, -1, 0.1]), "contact[0].std_m",
                     "must be 3 positive finite numbers, got [0.1, -1, 0.1]"),
    "non-SPD cov": (_use_cov([[1e-3, 0, 0], [0, -1e-3, 0], [0, 0, 1e-3]]), "contact[0].cov_m2",
                    "positive definite"),
    "non-symmetric cov": (_use_cov([[1e-3, 1e-4, 0], [0, 1e-3, 0], [0, 0, 1e-3]]), "contact[0].cov_m2", "symmetric"),
    "cov not 3x3": (_use_cov([[1e-3, 0], [0, 1e-3]]), "contact[0].cov_m2", "3x3"),
    "both std and cov": (_set("contact.0.cov_m2", np.eye(3).tolist()), "contact[0].cov_m2",
                         "either std_m or cov_m2, not both"),
    "neither std nor cov": (_set("contact.0.std_m", DEL), "contact[0].std_m", "give std_m"),
    "confidence 0": (_set("controller.confidence", 0), "controller.confidence", "strictly between 0 and 1"),
    "unknown velocity rule": (_set("controller.velocity_rule", "newton"), "controller.velocity_rule",
                              "must be one of 'auto', 'eq4'"),
    "velocity rule not a string": (_set("controller.velocity_rule", 4), "controller.velocity_rule", "got 4"),
    "cap not a bool": (_set("controller.cap_at_path_speed", 1), "controller.cap_at_path_speed", "must be true or false"),
    "confidence 1": (_set("controller.confidence", 1.0), "controller.confidence", "strictly between 0 and 1"),
    "contact named by no segment": (_set("segment.2.contact", DEL), "contact[0].name",
                                    "not named by any segment"),
    "segment names undefined contact": (_set("segment.2.contact", "tabel"), "segment[2].contact",
                                        "no [[contact]] named \"tabel\" (did you mean 'table'?)"),
    "contact named by two segments": (_set("segment.1.contact", "table"), "segment[2].contact",
                                      "already ends segment[1]"),
    "unknown surface geom": (_set("contact.0.surface", "tabel"), "contact[0].surface",
                             "no geom \"tabel\" in the environment file (did you mean 'table'?)"),
    "non-colliding surface": (_set("contact.0.surface", "floor"), "contact[0].surface", "does not collide"),
    "missing environment file": (_set("environment", "nope.xml"), "environment", "\"nope.xml\" not found"),
    "approach velocity outside the safe range": (_set("contact.0.approach_velocity_mps", 0.5),
                                                 "contact[0].approach_velocity_mps", "safe range"),
    "v_min >= v_max": (_set("controller.v_min_mps", 0.3), "controller.v_max_mps", "greater than"),
    "force on a motion axis": (_set("segment.3.force_n", [1.0, 0.0, -5.0]), "segment[3].force_n",
                               "non-zero on axis x"),
    "bad force axis": (_set("segment.3.force_axes", ["z", "w"]), "segment[3].force_axes", "axis names"),
    "repeated force axis": (_set("segment.3.force_axes", ["z", "z"]), "segment[3].force_axes", "twice"),
    "non-unit quaternion": (_set("orientation_wxyz", [0.0, 0.5, 0.0, 0.0]), "orientation_wxyz", "norm 0.5"),
    "negative seed": (_set("seed", -1), "seed", "integer >= 0"),
    "float seed": (_set("seed", 1.5), "seed", "integer >= 0"),
    "no segments": (_set("segment", []), "segment", "non-empty array"),
    "timeout shorter than P": (_set("controller.timeout_s", 5.0), "controller.timeout_s", "nominal duration"),
    "segment not a table": (_set("segment.0", 3), "segment[0]", "must be a table"),
}


@pytest.mark.parametrize("case", list(BAD), ids=list(BAD))
def test_bad_input_names_file_and_field(zigzag_dict, case):
    mutate, field_path, fragment = BAD[case]
    mutate(zigzag_dict)
    err = problems_of(zigzag_dict, source="zigzag.toml")
    assert isinstance(err, ValueError)
    lines = str(err).splitlines()
    assert all(line.startswith("zigzag.toml: ") for line in lines), lines
    hits = [line for line in lines if line.startswith(f"zigzag.toml: {field_path}: ")]
    assert hits, lines
    assert any(fragment in line for line in hits), hits
    assert len(lines) == 1, lines  # one problem, one line: no knock-on errors


def test_exact_message_format(zigzag_dict):
    zigzag_dict["contact"][0]["std_m"] = [0.1, -1, 0.1]
    err = problems_of(zigzag_dict, source="zigzag.toml")
    assert str(err) == "zigzag.toml: contact[0].std_m: must be 3 positive finite numbers, got [0.1, -1, 0.1]"
    assert err.problems == [("contact[0].std_m", "must be 3 positive finite numbers, got [0.1, -1, 0.1]")]
    assert err.source == "zigzag.toml"


def test_several_problems_in_one_file(tmp_path):
    text = (scene.SCENES_DIR / "three_contacts.toml").read_text()
    text = text.replace('name = "three_contacts"', 'name = 7')
    text = text.replace("confidence = 0.95", "confidence = 1.0")
    text = text.replace("debounce_s = 0.004", "debounce_s = 0.004\ndebounse_s = 0.004")
    text = text.replace("duration_s = 2.75", "duration_s = 0.0", 1)
    text = text.replace("std_m = [0.07, 0.07, 0.07]", "std_m = [0.07, nan, 0.07]", 1)
    text = text.replace('surface = "obstacle"', 'surface = "obstacel"')
    path = tmp_path / "broken.toml"
    path.write_text(text)
    with pytest.raises(TaskError) as info:
        load_task(path)
    lines = str(info.value).splitlines()
    assert all(line.startswith("broken.toml: ") for line in lines)
    fields = [p for p, _ in info.value.problems]
    assert fields == ["name", "controller.debounse_s", "controller.confidence", "segment[1].duration_s",
                      "contact[0].std_m", "contact[2].surface"], lines
    assert "did you mean 'debounce_s'" in lines[1]
    assert "did you mean 'obstacle'" in lines[5]


def test_load_by_file_name_and_path(tasks):
    assert load_task("zigzag.toml") == tasks["zigzag"]
    assert load_task(scene.SCENES_DIR / "approach.toml") == tasks["approach"]


def test_file_level_errors(tmp_path):
    with pytest.raises(TaskError, match=r"zigzg: no built-in task of that name \(did you mean 'zigzag'\?\)"):
        load_task("zigzg")
    with pytest.raises(TaskError, match="missing.toml: task file not found"):
        load_task(tmp_path / "missing.toml")
    bad = tmp_path / "syntax.toml"
    bad.write_text("name = \n")
    with pytest.raises(TaskError, match="syntax.toml: not valid TOML"):
        load_task(bad)
    with pytest.raises(TaskError, match="<gui>: must be a table"):
        task_from_dict([1, 2], source="<gui>")


def test_invalid_mjcf_environment(tmp_path, zigzag_dict):
    (tmp_path / "broken.xml").write_text("<mujoco><worldbody><geom name='table' type='box'")
    zigzag_dict["environment"] = str(tmp_path / "broken.xml")
    err = problems_of(zigzag_dict)
    assert err.problems[0][0] == "environment" and "not a valid MJCF file" in err.problems[0][1]


def test_reachability_solved_once_per_distinct_point(monkeypatch, zigzag_dict):
    arm = reach._arm()
    calls = []
    real = arm.solve_ik

    def counting(p, R, **kw):
        calls.append(tuple(p))
        return real(p, R, **kw)

    monkeypatch.setattr(arm, "solve_ik", counting)
    # Fresh points (never seen by the cache), one of them used twice.
    zigzag_dict["start_position_m"] = [0.4321, 0.0123, 0.3]
    zigzag_dict["segment"][0]["position_m"] = [0.4321, 0.0123, 0.1]
    zigzag_dict["segment"][1]["position_m"] = [0.4321, 0.0123, 0.3]
    task_from_dict(zigzag_dict)
    assert len(calls) == len(set(calls)) == 2
    task_from_dict(zigzag_dict)
    assert len(calls) == 2  # cached


def test_reach_error():
    """Reachable poses near the edge of the three_contacts scene; far ones are not."""
    for p in ([0.71, 0.25, -0.005], [0.71, 0.235, 0.015], [0.685, 0.235, 0.015]):
        assert reach.reach_error(p, schema.DOWN_WXYZ) < reach.REACH_TOL
    assert reach.reach_error([1.5, 0.0, 0.2], schema.DOWN_WXYZ) > 0.01


# ----------------------------------------------------------------------------- helpers
def _to_toml(data: dict) -> str:
    """Minimal TOML writer for the task layout (tests only)."""

    def val(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return json.dumps(v)
        if isinstance(v, list):
            return "[" + ", ".join(val(x) for x in v) + "]"
        return repr(v)

    out = [f"{k} = {val(v)}" for k, v in data.items() if not isinstance(v, (dict, list)) or
           (isinstance(v, list) and not (v and isinstance(v[0], dict)))]
    for k, v in data.items():
        if isinstance(v, dict):
            out.append(f"[{k}]")
            out += [f"{kk} = {val(vv)}" for kk, vv in v.items()]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                out.append(f"[[{k}]]")
                out += [f"{kk} = {val(vv)}" for kk, vv in item.items()]
    return "\n".join(out) + "\n"


# ----------------------------------------------------------------------------- bounds and names
BOUNDS = {  # every number finite and physically sensible (issue 30: 1e200 overflowed downstream)
    "huge process noise": (_set("contact.0.process_std_m", 1e200), "contact[0].process_std_m",
                           "must be a finite number >= 0 and at most 1 [m], got 1e+200"),
    "huge std": (_set("contact.0.std_m", [1e150] * 3), "contact[0].std_m",
                 "must be all in [1e-09, 1] [m], got [1e+150, 1e+150, 1e+150]"),
    "huge cov": (_use_cov([[1e150, 0, 0], [0, 1e150, 0], [0, 0, 1e150]]), "contact[0].cov_m2", "every entry in [-1, 1]"),
    "huge measurement std": (_set("contact.0.measurement_std_m", 5.0), "contact[0].measurement_std_m", "at most 1 [m]"),
    "huge beta": (_set("contact.0.beta", 1e9), "contact[0].beta", "at most 1 [m/s per N], got 1000000000.0"),
    "huge stiffness": (_set("controller.stiffness", [1e300] * 6), "controller.stiffness", "in [0, 100000] (N/m x3"),
    "huge damping": (_set("controller.damping_ratio", 1e6), "controller.damping_ratio", "at most 10"),
    "huge speed": (_set("controller.v_max_mps", 1e10), "controller.v_max_mps", "at most 2 [m/s]"),
    "huge threshold": (_set("controller.contact_threshold_n", 1e9), "controller.contact_threshold_n", "at most 50 [N]"),
    "huge debounce": (_set("controller.debounce_s", 1e5), "controller.debounce_s", "at most 1 [s]"),
    "huge stable time": (_set("controller.stable_contact_s", 1e6), "controller.stable_contact_s", "at most 10 [s]"),
    "huge force noise": (_set("noise.ft_force_n", 1e100), "noise.ft_force_n", "at most 10 [N]"),
    "huge encoder noise": (_set("noise.encoder_rad", 1.0), "noise.encoder_rad", "at most 0.01 [rad]"),
    "huge segment force": (_set("segment.3.force_n", [0.0, 0.0, -1e9]), "segment[3].force_n", "in [-50, 50] [N]"),
    "huge start": (_set("start_position_m", [1e200, 0.0, 0.3]), "start_position_m", "in [-2, 2] [m], got [1e+200"),
    "huge waypoint": (_set("segment.1.position_m", [0.5, 0.0, 1e300]), "segment[1].position_m", "in [-2, 2] [m]"),
    "huge duration": (_set("segment.1.duration_s", 1e300), "segment[1].duration_s", "in [0.01, 600] [s]"),
    "huge seed": (_set("seed", 2**64), "seed", "in [0, 9.22337e+18]"),
    "absolute name": (_set("name", "/abs/path"), "name", 'at most 64 characters: letters, digits, \' \', \'_\', \'.\' or '
                                                      '\'-\' (not starting with \'.\'), got "/abs/path"'),
    "climbing name": (_set("name", "../../../../x"), "name", 'got "../../../../x"'),
    "hidden name": (_set("name", ".x"), "name", "not starting with '.'"),
    "long name": (_set("name", "x" * 65), "name", 'got "' + "x" * 64 + '..."'),
    "markup name": (_set("name", "<b>x</b>"), "name", "at most 64 characters"),
    "contact path name": (_set("contact.0.name", "a/b/../../x"), "contact[0].name", 'got "a/b/../../x"'),
}


@pytest.mark.parametrize("case", list(BOUNDS), ids=list(BOUNDS))
def test_every_number_is_bounded_and_names_are_safe(zigzag_dict, case):
    mutate, field_path, fragment = BOUNDS[case]
    mutate(zigzag_dict)
    lines = str(problems_of(zigzag_dict, source="zigzag.toml")).splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"zigzag.toml: {field_path}: must be "), lines
    assert fragment in lines[0], lines


def test_names_of_safe_characters_are_accepted(zigzag_dict):
    zigzag_dict["name"] = "My task 2.v-1_a"
    assert task_from_dict(zigzag_dict).name == "My task 2.v-1_a"


def test_contacts_that_end_and_normals_round_trip_and_bad_ones_are_refused():
    """lift_and_retouch releases its first contact; ramp's contact has its own normal and press.
    A release of a contact not made before, a non-unit normal and a bad press are each one error
    naming the field."""
    lift, ramp = load_task("lift_and_retouch"), load_task("ramp")
    assert lift.segments[2].release == ("first",)
    assert task_from_dict(lift.to_dict(), source="x.toml").segments == lift.segments
    c = ramp.contact("ramp")
    np.testing.assert_allclose(c.normal, [0.0, -0.34202, 0.93969], atol=1e-5)
    assert np.linalg.norm(c.normal) == pytest.approx(1.0, abs=1e-12) and c.press_n == 5.0
    assert task_from_dict(ramp.to_dict(), source="x.toml").contacts == ramp.contacts
    d = copy.deepcopy(lift.to_dict())
    d["segment"][0]["release"] = ["first"]          # before it is made
    d["segment"][4]["release"] = ["nothing"]
    msg = str(problems_of(d))
    assert "segment[0].release" in msg and "segment[4].release" in msg
    d = copy.deepcopy(ramp.to_dict())
    d["contact"][0]["normal"] = [0.0, 0.0, 5.0]
    d["contact"][0]["press_n"] = -1.0
    msg = str(problems_of(d))
    assert "contact[0].normal" in msg and "contact[0].press_n" in msg


def test_a_segments_orientation_round_trips_and_a_hold_cannot_turn():
    t = load_task("tilt")
    qs = t.orientations()
    np.testing.assert_allclose(qs[0], [-0.300706, 0.953717, 0.0, 0.0], atol=1e-6)
    assert qs[1] == (0.0, 1.0, 0.0, 0.0) and qs[2] == qs[1]  # the last keeps the one before
    assert [w.quat_wxyz.tolist() for w in t.waypoints()] == [list(q) for q in qs]
    assert task_from_dict(t.to_dict(), source="x.toml").segments == t.segments
    d = copy.deepcopy(t.to_dict())
    d["segment"].insert(1, {"position_m": d["segment"][0]["position_m"], "duration_s": 0.5,
                            "orientation_wxyz": [0.0, 1.0, 0.0, 0.0]})   # a hold that would turn
    d["segment"][2]["orientation_wxyz"] = [0.0, 2.0, 0.0, 0.0]            # not unit
    msg = str(problems_of(d))
    assert "segment[1].orientation_wxyz: a segment that does not move" in msg
    assert "segment[2].orientation_wxyz: must be a unit quaternion" in msg


USER_TASKS = sorted((pathlib.Path(__file__).resolve().parents[2] / "benchmarks" / "tasks").glob("*.toml"))


@pytest.mark.parametrize("path", USER_TASKS, ids=[p.stem for p in USER_TASKS])
def test_the_benchmarks_hand_written_tasks_load_and_their_scenes_compile(path):
    """benchmarks/bench_user_tasks.py's tasks: valid files whose environments compile with every
    surface their contacts name, each contact ending one segment."""
    t = load_task(path)
    assert t.name == path.stem
    sc = scene.load_scene(t.environment_path, t.required_geoms)
    assert {c.surface for c in t.contacts} <= set(sc.env_geoms)
    assert sorted(s.contact for s in t.segments if s.contact) == sorted(t.contact_names)
