"""C-infinity velocity profile (Eq. 7), path retiming and SLERP."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import integrate

from cc_viz.model.rotations import orientation_along, slerp
from cc_viz.planning import clock, smooth_step as smooth_step_mod
from cc_viz.planning.retiming import Approach, Release, retime
from cc_viz.planning.smooth_step import position_profile, smooth_step, smooth_step_integral, velocity_profile

L, D = 0.3, 2.0  # one minimum-jerk segment: 0.3 m in 2 s (peak speed 0.28125 m/s)


def min_jerk(dt=1e-3, length=L, duration=D):
    t = np.linspace(0.0, duration, int(round(duration / dt)) + 1)
    u = t / duration
    s = length * (10 * u**3 - 15 * u**4 + 6 * u**5)
    v = length * 30 * u**2 * (1 - u) ** 2 / duration
    return t, s, v


def two_segments(dt=1e-3):
    t1, s1, v1 = min_jerk(dt)
    t2, s2, v2 = min_jerk(dt, 0.2, 1.5)
    return (np.concatenate([t1, D + t2[1:]]), np.concatenate([s1, L + s2[1:]]), np.concatenate([v1, v2[1:]]))


def nominal_speed(t_nom, v_nom, t):
    return np.interp(t, t_nom, v_nom, left=0.0, right=0.0)


def assert_speed_continuous(tm):
    dv = np.abs(np.diff(tm.v))
    bound = np.maximum(np.abs(tm.a[:-1]), np.abs(tm.a[1:])) * tm.dt
    assert np.all(dv <= 1.05 * bound + 0.5 * np.abs(tm.jerk[:-1]) * tm.dt**2 + 1e-12)
    assert np.all(np.diff(tm.s) >= 0.0)


# ----------------------------------------------------------------------------- smooth step
def test_smooth_step_values_and_no_warnings():
    grid = np.concatenate([
        -np.logspace(-300, 300, 61), [0.0, 5e-324, 1e-310, 1e-300, 1e-200, 1e-16], np.linspace(1e-6, 1 - 1e-6, 2001),
        [1 - 1e-12, 1 - 1e-15, 1 - 1e-16, np.nextafter(1.0, 0.0), 1.0, 1 + 1e-16], 1 + np.logspace(-300, 300, 61),
        [np.inf, -np.inf, 1e308, -1e308],
    ])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        sg = smooth_step(grid)
        v = velocity_profile(grid, 1.2, 0.5)
        slope = np.gradient(velocity_profile(np.linspace(-1, 2, 3001), 1.2, 0.5))
    assert np.all(np.isfinite(sg)) and np.all(np.isfinite(v)) and np.all(np.isfinite(slope))
    assert np.all((sg >= 0) & (sg <= 1))
    assert np.all(sg[grid <= 0] == 0.0) and np.all(sg[grid >= 1] == 1.0)
    assert velocity_profile(0.0, 1.2, 0.5) == 1.2 and velocity_profile(1.0, 1.2, 0.5) == 0.5
    assert velocity_profile(-3.0, 1.2, 0.5) == 1.2 and velocity_profile(7.0, 1.2, 0.5) == 0.5
    assert smooth_step(0.5) == 0.5
    x = np.linspace(0.01, 0.99, 99)
    np.testing.assert_allclose(smooth_step(x), np.exp(-1 / x) / (np.exp(-1 / x) + np.exp(-1 / (1 - x))), rtol=1e-13)
    np.testing.assert_allclose(smooth_step(x) + smooth_step(1 - x), 1.0, atol=1e-15)  # symmetry
    assert np.all(np.diff(smooth_step(np.linspace(0.002, 0.998, 999))) >= 0)
    assert np.all(np.diff(smooth_step(np.linspace(0.03, 0.97, 999))) > 0)
    with pytest.raises(ValueError, match="tau must not contain NaN"):
        smooth_step([0.1, np.nan])


def _boundary_jump(fn, h, k):
    """Largest jump between consecutive k-th finite differences near tau = 0 and tau = 1."""
    n = int(round(0.25 / h))
    tau = h * np.arange(-n, 4 * n + 1)  # -0.25 .. 1.0 .. 1.25 on the grid
    d = np.diff(fn(tau), k) / h**k
    assert np.all(np.isfinite(d))
    centre = tau[: len(d)] + 0.5 * k * h
    jumps = np.abs(np.diff(d))
    near = (np.abs(centre[:-1]) < 0.1) | (np.abs(centre[:-1] - 1) < 0.1)
    return jumps[near].max()


@pytest.mark.parametrize("k", [1, 2, 3, 4])
def test_profile_derivatives_continuous_across_0_and_1(k):
    fn = lambda tau: velocity_profile(tau, 1.2, 0.5)  # noqa: E731
    j1, j2 = _boundary_jump(fn, 2e-3, k), _boundary_jump(fn, 1e-3, k)
    # continuous k-th derivative: the jump shrinks like h; a discontinuity would not shrink
    assert j2 < 0.6 * j1


def test_derivative_check_detects_a_c1_step():
    """Negative control: the cubic smoothstep 3u^2 - 2u^3 has a jump in its 2nd derivative."""
    cubic = lambda tau: np.where(tau <= 0, 0.0, np.where(tau >= 1, 1.0, 3 * tau**2 - 2 * tau**3))  # noqa: E731
    assert _boundary_jump(cubic, 1e-3, 1) < 0.6 * _boundary_jump(cubic, 2e-3, 1)
    assert _boundary_jump(cubic, 1e-3, 2) > 0.9 * _boundary_jump(cubic, 2e-3, 2)


def test_integral_of_smooth_step():
    assert smooth_step_integral(1.0) == 0.5
    assert position_profile(1.0, 0.0, 1.0, 1.0) == 0.5
    val, err = integrate.quad(lambda x: smooth_step(x), 0.0, 1.0, epsabs=1e-14, epsrel=1e-13, limit=200)
    assert val == pytest.approx(0.5, abs=1e-13)
    for tau in (1e-3, 0.1, 0.3, 0.5, 0.5 + 1e-9, 0.77, 0.999):
        ref, _ = integrate.quad(lambda x: smooth_step(x), 0.0, tau, epsabs=1e-14, epsrel=1e-13, limit=200)
        assert smooth_step_integral(tau) == pytest.approx(ref, abs=1e-14)
    np.testing.assert_array_equal(smooth_step_integral([-1.0, 0.0, 2.0]), [0.0, 0.0, 1.5])


@settings(max_examples=40, deadline=None, database=None, derandomize=True)
@given(st.floats(-0.5, 1.5), st.floats(0.0, 2.0), st.floats(0.0, 2.0), st.floats(0.05, 5.0))
def test_position_profile_matches_quadrature(tau, v1, v2, T):
    # quadrature of Eq. 7 over the window part, plus the constant v2 after the window
    ref, _ = integrate.quad(lambda t: velocity_profile(t / T, v1, v2), 0.0, min(tau, 1.0) * T,
                            epsabs=1e-14, epsrel=1e-13, limit=200)
    ref += v2 * T * max(tau - 1.0, 0.0)
    assert position_profile(tau, v1, v2, T) == pytest.approx(ref, abs=1e-12)


def test_position_profile_paper_example():
    # paper Fig.: 1.2 -> 0.5 in unit time: distance (1.2 + 0.5) / 2
    assert position_profile(1.0, 1.2, 0.5, 1.0) == pytest.approx(0.85, abs=1e-15)
    assert position_profile(3.0, 1.2, 0.5, 2.0) == pytest.approx(1.7 + 0.5 * 2 * 2, abs=1e-14)
    with pytest.raises(ValueError, match="T must be > 0"):
        position_profile(0.5, 1.0, 1.0, 0.0)


# ----------------------------------------------------------------------------- retiming
def test_no_events_reproduces_nominal():
    t, s, v = two_segments()
    for kw in (dict(v_nom=v), dict()):
        tm = retime(t, s, [], **kw)
        assert len(tm.t) == len(t) and tm.t_end == pytest.approx(t[-1], abs=1e-12)
        np.testing.assert_allclose(tm.t, t, atol=1e-12)
        np.testing.assert_allclose(tm.s, s, atol=1e-12)
        np.testing.assert_allclose(tm.v, v, atol=1e-5 if not kw else 1e-12)
        assert tm.windows == ()
    # a finer output grid interpolates the nominal timing
    tm = retime(t, s, [], v_nom=v, dt=2.5e-4)
    u = tm.t / D
    ref = np.where(tm.t <= D, L * (10 * u**3 - 15 * u**4 + 6 * u**5), np.nan)
    m = tm.t <= D
    np.testing.assert_allclose(tm.s[m], ref[m], atol=1e-12)


def test_constant_nominal_speed_closed_form():
    """Nominal at constant v1: the window covers T (v1 + v2) / 2, so t1 is known exactly."""
    v1, v2, T, s_c = 0.2, 0.05, 0.5, 0.6
    t = np.linspace(0.0, 5.0, 5001)
    tm = retime(t, v1 * t, [Approach(s_c, v2, T)], v_nom=np.full_like(t, v1), end="clip")
    w = tm.windows[0]
    assert w.status == "ok"
    assert w.t_start == pytest.approx((s_c - T * (v1 + v2) / 2) / v1, abs=1e-11)
    assert w.t_end == pytest.approx(w.t_start + T, abs=1e-15)
    assert w.s_end == pytest.approx(s_c, abs=1e-12)
    assert tm.t_end == pytest.approx(w.t_end + (1.0 - s_c) / v2, abs=1e-9)
    k = np.searchsorted(tm.t, w.t_start + 0.3 * T)
    assert tm.s[k] == pytest.approx(w.s_start + position_profile((tm.t[k] - w.t_start) / T, v1, v2, T), abs=1e-12)
    assert tm.v[-1] == v2 and tm.s[-1] == 1.0


@settings(max_examples=30, deadline=None, database=None, derandomize=True)
@given(st.floats(0.06, 0.29), st.floats(0.005, 0.5), st.floats(0.05, 0.8))
def test_approach_reaches_v2_at_s_c(s_c, v2, T):
    t, s, v = min_jerk()
    tm = retime(t, s, [Approach(s_c, v2, T)], v_nom=v)
    w = tm.windows[0]
    assert w.kind == "approach" and w.status in ("ok", "shortened")
    assert w.s_end == pytest.approx(s_c, abs=1e-9)
    assert tm.v_at(tm.t_at(s_c)) == pytest.approx(v2, rel=1e-6)
    after = (tm.t >= w.t_end) & (tm.t < tm.windows[1].t_start)
    np.testing.assert_array_equal(tm.v[after], v2)
    before = tm.t <= w.t_start
    np.testing.assert_allclose(tm.v[before], nominal_speed(t, v, tm.t[before]), atol=1e-9)
    np.testing.assert_allclose(tm.s[before], np.interp(tm.t[before], t, s), atol=1e-7)
    if w.status == "ok":
        assert w.duration == T
    else:
        assert w.t_start == 0.0 and w.duration < T
    # the final stop lands exactly on the path end at rest
    stop = tm.windows[-1]
    assert stop.kind == "stop" and tm.s[-1] == L and tm.v[-1] == 0.0
    assert stop.s_end == pytest.approx(L, abs=1e-9)
    assert_speed_continuous(tm)


@pytest.mark.parametrize("v2", [0.02, 0.5])  # slower and faster than the nominal
def test_approach_then_release_lands_on_nominal(v2):
    t, s, v = two_segments()
    events = [Approach(0.2, v2, 0.3), Release(0.25, 0.4)]
    tm = retime(t, s, events, v_nom=v)
    a, r = tm.windows
    assert (a.kind, a.status, r.kind, r.status) == ("approach", "ok", "release", "ok")
    assert r.s_start == pytest.approx(0.25, abs=1e-12)
    assert r.t_start == pytest.approx(a.t_end + (0.25 - 0.2) / v2, abs=1e-12)
    after = tm.t > r.t_end
    assert after.sum() > 100
    np.testing.assert_allclose(tm.s[after], np.interp(tm.t[after] - r.offset, t, s), atol=1e-7)
    np.testing.assert_allclose(tm.v[after], nominal_speed(t, v, tm.t[after] - r.offset), atol=5e-6)
    assert tm.t_end == pytest.approx(t[-1] + r.offset, abs=1e-12)
    assert tm.s[-1] == s[-1] and tm.v[-1] == pytest.approx(0.0, abs=1e-12)
    # slowing down makes the plan later than nominal, speeding up earlier
    assert (r.offset > 0) == (v2 < 0.2)
    assert_speed_continuous(tm)
    # acceleration also continuous across the window edges
    for edge in (a.t_start, a.t_end, r.t_start, r.t_end):
        k = int(np.searchsorted(tm.t, edge))
        assert abs(tm.a[k] - tm.a[k - 1]) <= 1.5 * np.abs(tm.jerk[k - 2:k + 2]).max() * tm.dt + 1e-9


def test_window_clipped_at_start_is_shortened_or_late():
    t, s, v = min_jerk()
    tm = retime(t, s, [Approach(0.01, 0.05, 0.8)], v_nom=v)
    w = tm.windows[0]
    assert w.status == "shortened" and w.t_start == 0.0 and w.duration < 0.8
    assert w.s_end == pytest.approx(0.01, abs=1e-12) and w.v_end == pytest.approx(0.05, abs=1e-15)
    tm = retime(t, s, [Approach(0.0, 0.05, 0.4)], v_nom=v)  # p_c at the start: cannot slow down first
    w = tm.windows[0]
    assert w.status == "late" and w.t_start == 0.0 and w.duration == 0.4
    assert w.s_end > 0.0
    assert_speed_continuous(tm)


def test_overlapping_windows():
    t, s, v = two_segments()
    # the second approach's window would start before the release has finished
    first = [Approach(0.1, 0.05, 0.3), Release(0.12, 0.5)]
    s_release_end = retime(t, s, first, v_nom=v).windows[1].s_end
    s_c = s_release_end + 0.01
    events = first + [Approach(s_c, 0.03, 0.5)]
    tm = retime(t, s, events, v_nom=v)
    a1, r, a2, stop = tm.windows
    assert r.status == "ok" and a2.status == "shortened"
    assert a2.t_start == pytest.approx(r.t_end, abs=1e-12) and a2.s_end == pytest.approx(s_c, abs=1e-9)
    assert a2.duration < 0.5
    # ... and one that starts inside the release window is late: v2 is reached after s_c
    tm = retime(t, s, first + [Approach(s_release_end - 0.001, 0.03, 0.5)], v_nom=v)
    a2 = tm.windows[2]
    assert a2.status == "late" and a2.t_start == pytest.approx(r.t_end, abs=1e-12) and a2.s_end > s_release_end
    # a release whose s_e comes before the approach window ends is delayed to the window end
    tm = retime(t, s, [Approach(0.0, 0.05, 0.4), Release(0.005, 0.3)], v_nom=v)  # a late approach
    assert tm.windows[0].status == "late" and tm.windows[0].s_end > 0.005
    assert tm.windows[1].status == "delayed" and tm.windows[1].t_start == tm.windows[0].t_end
    tm = retime(t, s, [Approach(0.1, 0.05, 0.3), Release(0.1, 0.3)], v_nom=v)
    assert tm.windows[1].status == "ok" and tm.windows[1].t_start == pytest.approx(tm.windows[0].t_end, abs=1e-12)
    # consecutive approaches: the second blends from the first one's speed
    tm = retime(t, s, [Approach(0.1, 0.1, 0.3), Approach(0.2, 0.05, 0.4)], v_nom=v)
    a1, a2, stop = tm.windows
    assert a2.v_start == pytest.approx(0.1, abs=1e-15)
    assert a2.t_start == pytest.approx(a1.t_end + (0.2 - 0.2 * (0.1 + 0.05) - 0.1) / 0.1, abs=1e-10)
    # a release on the nominal clock does nothing
    tm = retime(t, s, [Release(0.1, 0.3)], v_nom=v)
    assert tm.windows[0].status == "skipped"
    np.testing.assert_allclose(tm.s, s, atol=1e-12)
    for tm in (retime(t, s, events, v_nom=v),):
        assert_speed_continuous(tm)


def test_end_modes():
    t, s, v = min_jerk()
    stop = retime(t, s, [Approach(0.2, 0.05, 0.4)], v_nom=v, stop_duration=0.6)
    w = stop.windows[-1]
    assert w.kind == "stop" and w.duration == 0.6
    assert w.s_start == pytest.approx(L - 0.05 * 0.6 / 2, abs=1e-12)
    assert stop.t_end == pytest.approx(w.t_end, abs=1e-15)
    clip = retime(t, s, [Approach(0.2, 0.05, 0.4)], v_nom=v, end="clip")
    assert len(clip.windows) == 1 and clip.v[-1] == 0.05 and clip.s[-1] == L
    assert clip.t_end == pytest.approx(clip.windows[0].t_end + (L - 0.2) / 0.05, abs=1e-9)
    assert stop.t_end == pytest.approx(clip.t_end + 0.3, abs=1e-9)  # a stop costs T/2 extra
    # not enough room for the full stop: it is shortened to end at the path end
    short = retime(t, s, [Approach(L - 0.001, 0.05, 0.4)], v_nom=v, stop_duration=1.0)
    w = short.windows[-1]
    assert w.status == "shortened" and w.duration == pytest.approx(2 * 0.001 / 0.05, abs=1e-9)
    assert short.s[-1] == L and short.v[-1] == 0.0


def test_t_at_inverts_s_at():
    t, s, v = two_segments()
    tm = retime(t, s, [Approach(0.2, 0.05, 0.3), Release(0.25, 0.4)], v_nom=v)
    q = np.linspace(0.001, s[-1] - 1e-3, 200)
    np.testing.assert_allclose(tm.s_at(tm.t_at(q)), q, atol=1e-12)
    assert tm.t_at(0.0) == 0.0
    with pytest.raises(ValueError, match="s must lie in"):
        tm.t_at(s[-1] + 0.01)


def test_scalar_lookups_equal_np_interp_exactly():
    """s_at / v_at / a_at take a fast path for one float; it must be np.interp, bit for bit."""
    t, s, v = two_segments()
    tm = retime(t, s, [Approach(0.2, 0.05, 0.3), Release(0.25, 0.4)], v_nom=v)
    rng = np.random.default_rng(0)
    xs = np.concatenate([rng.uniform(-0.5, tm.t[-1] + 0.5, 3000), tm.t[::50], [tm.t[0], tm.t[-1], -np.inf, np.inf]])
    for get, fp in ((tm.s_at, tm.s), (tm.v_at, tm.v), (tm.a_at, tm.a)):
        fast = np.array([get(float(x)) for x in xs])
        np.testing.assert_array_equal(fast, np.interp(xs, tm.t, fp))  # and the array path is np.interp
        np.testing.assert_array_equal(get(xs), fast)
        assert isinstance(get(0.5), float) and np.isnan(get(float("nan")))


@pytest.mark.parametrize(
    "events, kw, match",
    [
        ([Approach(0.4, 0.05, 0.3)], {}, "outside the path"),
        ([Approach(0.2, 0.05, 0.3), Release(0.1, 0.3)], {}, "path order"),
        (["x"], {}, "must be an Approach or a Release"),
        ([], dict(dt=0.0), "dt must be > 0"),
        ([], dict(end="brake"), "end must be 'stop' or 'clip'"),
        ([], dict(v_nom=np.zeros(3)), "v_nom must be"),
    ],
)
def test_retime_rejects_bad_input(events, kw, match):
    t, s, v = min_jerk()
    with pytest.raises(ValueError, match=match):
        retime(t, s, events, **kw)


def test_event_and_nominal_validation():
    with pytest.raises(ValueError, match="Approach.v2 must be > 0"):
        Approach(0.1, 0.0, 0.3)
    with pytest.raises(ValueError, match="Release.T must be > 0"):
        Release(0.1, -1.0)
    with pytest.raises(ValueError, match="t_nom must be strictly increasing"):
        retime([0.0, 0.0, 1.0], [0.0, 0.1, 0.2])
    with pytest.raises(ValueError, match="s_nom must be nondecreasing"):
        retime([0.0, 0.5, 1.0], [0.0, 0.2, 0.1])


# ----------------------------------------------------------------------------- SLERP
def axis_angle_quat(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])


def quat_angle(q0, q1):
    return 2 * np.arccos(np.clip(np.abs(np.sum(q0 * q1, axis=-1)), 0, 1))


@settings(max_examples=50, deadline=None, database=None, derandomize=True)
@given(st.integers(0, 2**32 - 1), st.floats(0.0, 3.1))
def test_slerp_constant_rate_and_shortest_arc(seed, angle):
    rng = np.random.default_rng(seed)
    q0 = rng.normal(size=4)
    q0 /= np.linalg.norm(q0)
    rel = axis_angle_quat(rng.normal(size=3), angle)
    w, v = q0[0], q0[1:]
    q1 = np.concatenate([[rel[0] * w - rel[1:] @ v], rel[0] * v + w * rel[1:] + np.cross(rel[1:], v)])  # rel * q0
    u = np.linspace(0, 1, 11)
    q = slerp(q0, q1, u)
    assert q.shape == (11, 4)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_angle(q0, q), u * angle, atol=1e-6)
    np.testing.assert_allclose(q[0], q0, atol=1e-15)
    np.testing.assert_allclose(q[-1], q1, atol=1e-15)
    np.testing.assert_allclose(slerp(q0, -q1, u), q, atol=1e-12)  # same rotation, shortest arc


def test_slerp_numbers_and_validation():
    q0 = np.array([1.0, 0, 0, 0])
    q1 = axis_angle_quat([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(slerp(q0, q1, 0.5), axis_angle_quat([0, 0, 1], np.pi / 4), atol=1e-15)
    assert slerp(q0, q1, 0.5).shape == (4,)
    np.testing.assert_allclose(slerp(q0, q0, 0.3), q0)
    tiny = axis_angle_quat([1, 0, 0], 1e-12)
    np.testing.assert_allclose(slerp(q0, tiny, 0.5), axis_angle_quat([1, 0, 0], 5e-13), atol=1e-15)
    with pytest.raises(ValueError, match="q1 must be non-zero"):
        slerp(q0, np.zeros(4), 0.5)
    with pytest.raises(ValueError, match="u must be a finite"):
        slerp(q0, q1, np.nan)


def test_orientation_along_arc_length():
    qa = np.array([1.0, 0, 0, 0])
    qb = axis_angle_quat([0, 0, 1], np.pi / 2)
    qc = -axis_angle_quat([0, 1, 0], np.pi / 2)  # sign flipped on purpose
    knots = np.array([0.0, 0.2, 0.5])
    q = orientation_along(knots, [qa, qb, qc], [0.1, 0.2, 0.35, -1.0, 9.0])
    np.testing.assert_allclose(q[0], slerp(qa, qb, 0.5), atol=1e-15)
    np.testing.assert_allclose(q[1], qb, atol=1e-15)
    np.testing.assert_allclose(np.abs(q[2] @ slerp(qb, qc, 0.5)), 1.0, atol=1e-15)
    np.testing.assert_allclose(q[3], qa)
    np.testing.assert_allclose(np.abs(q[4] @ qc), 1.0, atol=1e-15)
    assert orientation_along(knots, [qa, qb, qc], 0.1).shape == (4,)
    # a zero-length interval (pure rotation) appears as a jump at its arc length
    q = orientation_along([0.0, 0.2, 0.2, 0.4], [qa, qa, qb, qb], [0.2, 0.2 + 1e-12])
    np.testing.assert_allclose(q[0], qa)
    np.testing.assert_allclose(q[1], qb, atol=1e-12)
    with pytest.raises(ValueError, match="s_knots must be"):
        orientation_along([0.0, 0.3, 0.2], [qa, qb, qc], 0.1)


event_lists = st.lists(
    st.one_of(
        st.builds(Approach, st.floats(0.0, 0.5), st.floats(0.005, 0.6), st.floats(0.02, 1.0)),
        st.builds(Release, st.floats(0.0, 0.5), st.floats(0.02, 1.0)),
    ),
    max_size=4,
).map(lambda evs: sorted(evs, key=lambda e: e.s_c if isinstance(e, Approach) else e.s_e))


@settings(max_examples=40, deadline=None, database=None, derandomize=True)
@given(event_lists, st.sampled_from(["stop", "clip"]))
def test_any_event_sequence_gives_a_valid_timing(events, end):
    t, s, v = two_segments()
    tm = retime(t, s, events, v_nom=v, end=end)
    assert np.all(np.diff(tm.s) >= 0.0) and tm.s[0] == 0.0 and tm.s[-1] == s[-1]
    assert np.all(np.isfinite(tm.v)) and np.all(np.isfinite(tm.a)) and np.all(np.isfinite(tm.jerk))
    np.testing.assert_allclose(np.diff(tm.t), tm.dt, rtol=1e-9)
    dv = np.abs(np.diff(tm.v))
    bound = np.maximum(np.abs(tm.a[:-1]), np.abs(tm.a[1:])) * tm.dt
    assert np.all(dv <= 1.1 * bound + 0.5 * np.abs(tm.jerk[:-1]) * tm.dt**2 + 1e-9)
    for w in tm.windows:
        if w.kind == "approach" and w.status in ("ok", "shortened"):
            assert w.s_end == pytest.approx(events[w.event_index].s_c, abs=1e-9)
            assert w.v_end == pytest.approx(events[w.event_index].v2, rel=1e-12)
    clipped = any(w.status in ("late", "clipped") for w in tm.windows)
    if end == "stop" and not clipped:
        assert tm.v[-1] == pytest.approx(0.0, abs=1e-12)


def test_slerp_row_wise():
    rng = np.random.default_rng(5)
    q0 = rng.normal(size=(6, 4))
    q1 = rng.normal(size=(6, 4))
    u = rng.uniform(size=6)
    rows = slerp(q0, q1, u)
    assert rows.shape == (6, 4)
    for i in range(6):
        np.testing.assert_allclose(rows[i], slerp(q0[i], q1[i], u[i]), atol=1e-15)
    np.testing.assert_allclose(slerp(q0, q1[0], 0.25)[3], slerp(q0[3], q1[0], 0.25), atol=1e-15)
    with pytest.raises(ValueError, match="do not broadcast"):
        slerp(q0, q1, np.zeros(5))


def _masked_sigma(t):
    """smooth_step._sigma's general (masked) path, for any t."""
    out = np.where(t >= 1.0, 1.0, 0.0)
    inside = (t > 0.0) & (t < 1.0)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        out[inside] = smooth_step_mod.special.expit(1.0 / (1.0 - t[inside]) - 1.0 / t[inside])
    return out


def _clipped_eval(nom, fn, u, before, after):
    """clock.Nominal._eval's general path (clip, nan_to_num, both ends), for any u."""
    out = np.nan_to_num(fn(np.clip(u, nom.u0, nom.u_end)), nan=0.0)
    return np.where(u >= nom.u_end, after, np.where(u <= nom.u0, before, out))


@settings(max_examples=60, deadline=None)
@given(st.floats(-0.5, 2.5), st.floats(0.0, 2.5), st.integers(1, 40), st.booleans(), st.booleans())
def test_the_unmasked_fast_paths_give_the_general_paths_numbers(a, width, n, from_u0, to_end):
    """_sigma without masks when every tau is inside (0, 1), and Nominal._eval without clip,
    nan_to_num and the ends' where when every u is in the domain: bit for bit the general path,
    for points inside, outside and exactly on the ends."""
    t_nom, s_nom, v_nom = min_jerk()
    nom = clock.Nominal(t_nom, s_nom, v_nom)
    u = a + width * np.linspace(0.0, 1.0, n)
    if from_u0:
        u[0] = nom.u0
    if to_end:
        u[-1] = nom.u_end
    for fn, before, after in ((nom.spline, nom.s0, nom.s_end), (nom.d1, 0.0, 0.0), (nom.d2, 0.0, 0.0)):
        np.testing.assert_array_equal(nom._eval(fn, u, before, after), _clipped_eval(nom, fn, u, before, after))
    tau = u / 2.5
    np.testing.assert_array_equal(smooth_step_mod._sigma(tau), _masked_sigma(tau))
    inside = np.linspace(1e-9, 1.0 - 1e-9, n)
