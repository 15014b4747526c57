"""records.Recorder: each step's row (compiled, ``kernels.record_row`` from the step's and the
terms' records) holds what the numpy formulas below give, bit for bit, also after the buffer
grows (``Recorder.grow``); the known columns are the given ones; the phase is the one the step's
contact mode and alpha name, and the time in transition adds up while alpha > 0."""

import math

import numpy as np

from cc_viz.control.fast import kernels
from cc_viz.trial.records import Recorder
import step_calls

DT = 0.001
PHASES = dict(ph_default=10, ph_blending=11, ph_transition=12, ph_contact=13)  # ids unlike their order


def reference_phase(free: bool, alpha: float) -> int:
    """The record's phase id: contact once a contact is made in the segment, else by alpha."""
    if not free:
        return PHASES["ph_contact"]
    return PHASES["ph_transition"] if alpha >= 1.0 else PHASES["ph_blending"] if alpha > 0.0 else PHASES["ph_default"]


def _records():
    st_, terms = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)
    s = st_[0]
    s["dt"] = DT
    for k, v in PHASES.items():
        s[k] = v
    return s, terms[0]


def _add(rec, s, T):
    """One step's row, as ``Trial`` hands the recorder to the compiled step: grown when full."""
    rows, prev_v = rec.buffers()
    if s["rec_k"] >= rows.shape[0]:
        rec.grow()
        rows, prev_v = rec.buffers()
    step_calls.record_row(rows, prev_v, s, T)
    rec.k = int(s["rec_k"])


def test_rows_equal_the_formulas_and_survive_growth(monkeypatch):
    monkeypatch.setattr(Recorder, "INITIAL_STEPS", 8)  # grows twice in 20 steps
    rng = np.random.default_rng(3)
    n = 25
    t = np.cumsum(np.full(n, DT))
    known = {"t": t, "p_nominal": rng.normal(size=(n, 3)), "v_nominal": rng.normal(size=n)}
    rec = Recorder(n, known, DT)
    steps = [(rng.normal(size=3), rng.normal(size=3), float(rng.normal()), rng.normal(size=6), rng.normal(size=3),
              float(rng.choice([0.0, rng.uniform(), 1.0])), bool(rng.random() < 0.7), rng.normal(size=7))
             for _ in range(20)]
    s, T = _records()
    sizes = []
    for p_cmd, p, v_plan, xd, f, alpha, free, q in steps:
        s["p_ref"], T["p_true"], s["v"], T["xd"], s["f_true"] = p_cmd, p, v_plan, xd, f
        s["alpha"], s["free"], T["q_true"] = alpha, free, q
        T["p"], s["q"] = p + 1e-3, q + 1e-3  # the encoders' reading: the law's, not the record's
        _add(rec, s, T)
        sizes.append(rec.buffers()[0].shape[0])
    assert sizes[0] == 8 and sizes[-1] == 25 and len(set(sizes)) == 3  # 8 -> 16 -> 25 (at most n)
    out = rec.trimmed()
    assert rec.k == 20 and all(len(v) == 20 for v in out.values())
    assert all(v.flags["C_CONTIGUOUS"] for v in out.values())
    prev = np.zeros(3)
    in_transition = 0.0
    for k, (p_cmd, p, v_plan, xd, f, alpha, free, q) in enumerate(steps):
        v = xd[:3]
        assert np.array_equal(out["p_cmd"][k], p_cmd) and np.array_equal(out["p"][k], p)
        assert out["v_cmd"][k] == out["v_plan"][k] == v_plan
        assert out["v"][k] == math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        dv = v - prev
        assert out["a"][k] == (math.sqrt(dv[0] * dv[0] + dv[1] * dv[1] + dv[2] * dv[2]) / DT if k else 0.0)
        assert np.array_equal(out["force"][k], -f)
        assert out["alpha"][k] == alpha and out["phase"][k] == reference_phase(free, alpha)
        assert np.array_equal(out["q"][k], q)
        prev = v.copy()
        if alpha > 0.0:
            in_transition += DT
    assert {reference_phase(fr, a) for *_, a, fr, _ in steps} == set(PHASES.values())  # every phase seen
    assert s["in_transition"] == in_transition
    for key, col in known.items():
        assert np.array_equal(out[key], col[:20])


def test_a_full_recorder_does_not_grow_past_its_steps():
    rec = Recorder(3, {"t": np.arange(3.0), "p_nominal": np.zeros((3, 3)), "v_nominal": np.zeros(3)}, DT)
    s, T = _records()
    for i in range(3):
        s["p_ref"] = np.full(3, i)
        _add(rec, s, T)
    rec.grow()  # no room beyond n: the compiled step stops at R_ROWS and the trial ends (timeout)
    assert rec.buffers()[0].shape[0] == 3
    assert rec.k == 3 and rec.trimmed()["p_cmd"][:, 0].tolist() == [0.0, 1.0, 2.0]


def test_the_known_columns_are_each_tasks_own_and_kept_read_only():
    """nominal.known_columns keeps its last results: a kept one must be exactly what computing it
    gives, and a task that differs in any waypoint's position, orientation or duration, or in
    the step count, gets its own."""
    from cc_viz.planning.trajectory import Waypoint, build_trajectory
    from cc_viz.trial import nominal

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
        got = nominal.known_columns(start, down, wps, 1e-3, n)
        t = np.cumsum(np.full(n, 1e-3))
        p, v = nominal.nominal_at(build_trajectory(start, down, wps, dt=1e-3), t)
        assert np.array_equal(got["t"], t) and np.array_equal(got["p_nominal"], p), name
        assert np.array_equal(got["v_nominal"], v), name
        assert not any(a.flags.writeable for a in got.values())
        assert nominal.known_columns(start, down, wps, 1e-3, n) is got  # kept
    # the moved waypoint's path differs where it differs: the cache did not hand back the base's
    a, b = (nominal.known_columns(start, down, variants[k][0], 1e-3, 900)["p_nominal"] for k in ("base", "position"))
    assert np.abs(a - b).max() > 0.01
