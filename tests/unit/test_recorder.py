"""records.Recorder: each step's row (compiled, ``kernels.record_row``) holds what the numpy
formulas give, bit for bit, also after the buffer grows; the known columns are the given ones."""

import math

import numpy as np

from cc_viz.records import Recorder

DT = 0.001


def test_rows_equal_the_formulas_and_survive_growth(monkeypatch):
    monkeypatch.setattr(Recorder, "INITIAL_STEPS", 8)  # grows twice in 20 steps
    rng = np.random.default_rng(3)
    n = 25
    t = np.cumsum(np.full(n, DT))
    known = {"t": t, "p_nominal": rng.normal(size=(n, 3)), "v_nominal": rng.normal(size=n)}
    rec = Recorder(n, known, DT)
    steps = [(rng.normal(size=3), rng.normal(size=3), float(rng.normal()), rng.normal(size=6), rng.normal(size=3),
              float(rng.uniform()), int(rng.integers(0, 4)), rng.normal(size=7)) for _ in range(20)]
    for s in steps:
        rec.add(*s)
    out = rec.trimmed()
    assert rec.k == 20 and all(len(v) == 20 for v in out.values())
    assert all(v.flags["C_CONTIGUOUS"] for v in out.values())
    prev = np.zeros(3)
    for k, (p_cmd, p, v_plan, xd, f, alpha, phase, q) in enumerate(steps):
        v = xd[:3]
        assert np.array_equal(out["p_cmd"][k], p_cmd) and np.array_equal(out["p"][k], p)
        assert out["v_cmd"][k] == out["v_plan"][k] == v_plan
        assert out["v"][k] == math.sqrt(v.dot(v))
        dv = v - prev
        assert out["a"][k] == (math.sqrt(dv.dot(dv)) / DT if k else 0.0)
        assert np.array_equal(out["force"][k], -f)
        assert out["alpha"][k] == alpha and out["phase"][k] == phase and np.array_equal(out["q"][k], q)
        prev = v.copy()
    for key, col in known.items():
        assert np.array_equal(out[key], col[:20])


def test_a_full_recorder_ignores_further_steps():
    rec = Recorder(3, {"t": np.arange(3.0), "p_nominal": np.zeros((3, 3)), "v_nominal": np.zeros(3)}, DT)
    for i in range(5):
        rec.add(np.full(3, i), np.zeros(3), 0.0, np.zeros(6), np.zeros(3), 0.0, 0, np.zeros(7))
    assert rec.k == 3 and rec.trimmed()["p_cmd"][:, 0].tolist() == [0.0, 1.0, 2.0]


def test_the_known_columns_are_each_tasks_own_and_kept_read_only():
    """trial._known_columns keeps its last results: a kept one must be exactly what computing it
    gives, and a task that differs in any waypoint's position, orientation or duration, or in
    the step count, gets its own."""
    from cc_viz import trial
    from cc_viz.trajectory import Waypoint, build_trajectory

    down = np.array([0.0, 1.0, 0.0, 0.0])
    start = np.array([0.4, 0.0, 0.4])
    base = [Waypoint([0.5, 0.0, 0.3], down, 0.5), Waypoint([0.5, 0.1, 0.3], down, 0.4)]
    variants = {
        "base": (base, 900),
        "position": ([base[0], Waypoint([0.5, 0.12, 0.3], down, 0.4)], 900),
        "orientation": ([base[0], Waypoint([0.5, 0.1, 0.3], [0.0, 0.0, 1.0, 0.0], 0.4)], 900),
        "duration": ([base[0], Waypoint([0.5, 0.1, 0.3], down, 0.45)], 900),
        "steps": (base, 950),
    }
    for name, (wps, n) in variants.items():
        got = trial._known_columns(start, down, wps, 1e-3, n)
        t = np.cumsum(np.full(n, 1e-3))
        p, v = trial._nominal_at(build_trajectory(start, down, wps, dt=1e-3), t)
        assert np.array_equal(got["t"], t) and np.array_equal(got["p_nominal"], p), name
        assert np.array_equal(got["v_nominal"], v), name
        assert not any(a.flags.writeable for a in got.values())
        assert trial._known_columns(start, down, wps, 1e-3, n) is got  # kept
    # the moved waypoint's path differs where it differs: the cache did not hand back the base's
    a, b = (trial._known_columns(start, down, variants[k][0], 1e-3, 900)["p_nominal"] for k in ("base", "position"))
    assert np.abs(a - b).max() > 0.01
