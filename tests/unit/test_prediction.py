"""Contact Kalman filter (Eq. 1) and the anticipated-contact region (Eq. 5)."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats  # the reference cc_viz does not import (its start-up time)

from cc_viz.belief.region import (
    Belief, Crossing, confidence_to_lambda, ellipsoid, in_region, mahalanobis_sq, region_crossing,
)
from cc_viz.belief.prediction import ContactFilter


def random_spd(rng, scale=0.1, cond=100.0):
    Q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    eig = scale**2 * np.geomspace(1.0, 1.0 / cond, 3)
    rng.shuffle(eig)
    return Q @ np.diag(eig) @ Q.T


seeds = st.integers(0, 2**32 - 1)


def quat_to_matrix(q):
    w, x, y, z = q
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


# ----------------------------------------------------------------------------- Kalman filter
@settings(max_examples=50, deadline=None, database=None, derandomize=True)
@given(seeds)
def test_update_equals_product_of_gaussians(seed):
    rng = np.random.default_rng(seed)
    S1, S2 = random_spd(rng, 0.2), random_spd(rng, 0.01)
    mu1, y = rng.normal(size=3), rng.normal(size=3)
    kf = ContactFilter(mu1, cov=S1, R=S2)
    b = kf.update(y)
    inv = np.linalg.inv(S1 + S2)
    mu_ref = S2 @ inv @ mu1 + S1 @ inv @ y
    cov_ref = S1 @ inv @ S2
    np.testing.assert_allclose(b.mean, mu_ref, rtol=0, atol=1e-12)
    np.testing.assert_allclose(b.cov, cov_ref, rtol=0, atol=1e-12)
    assert kf.n_updates == 1


def test_scalar_update_numbers():
    # prior std 0.175 m (the paper's zig-zag guess), measurement std 1 cm, on each axis
    kf = ContactFilter([0.5, 0.0, 0.2], std=[0.175] * 3, R=np.eye(3) * 0.01**2)
    b = kf.update([0.5, 0.0, 0.1])
    k = 0.175**2 / (0.175**2 + 0.01**2)
    assert b.mean[2] == pytest.approx(0.2 + k * (0.1 - 0.2), abs=1e-15)
    assert b.std[2] == pytest.approx(np.sqrt(0.175**2 * 0.01**2 / (0.175**2 + 0.01**2)), rel=1e-12)
    np.testing.assert_allclose(b.std, [b.std[2]] * 3, rtol=1e-14)


@settings(max_examples=40, deadline=None, database=None, derandomize=True)
@given(seeds, st.integers(1, 12), st.floats(1e-5, 0.05), st.floats(1e-4, 0.5))
def test_covariance_spd_and_trace_nonincreasing(seed, n, r_std, p_std):
    rng = np.random.default_rng(seed)
    kf = ContactFilter(rng.normal(size=3), cov=random_spd(rng, p_std), R=random_spd(rng, r_std, cond=10))
    trace = np.trace(kf.belief.cov)
    for _ in range(n):
        b = kf.update(rng.normal(size=3) * 0.3)
        np.linalg.cholesky(b.cov)  # SPD
        np.testing.assert_array_equal(b.cov, b.cov.T)
        assert np.trace(b.cov) <= trace * (1 + 1e-12)
        trace = np.trace(b.cov)


def test_predict_with_general_A_B_Q():
    A = np.diag([1.0, 2.0, 0.5])
    B = np.array([[1.0], [0.0], [2.0]])
    Q = np.diag([1e-4, 0.0, 1e-6])
    kf = ContactFilter([1.0, 1.0, 1.0], std=[0.1, 0.2, 0.3], A=A, B=B, Q=Q)
    b = kf.predict([0.5])
    np.testing.assert_allclose(b.mean, [1.5, 2.0, 1.5], atol=1e-15)
    np.testing.assert_allclose(np.diag(b.cov), [0.01 + 1e-4, 0.16, 0.0225 + 1e-6], atol=1e-15)
    # defaults: A = I, B = 0, Q = 0 -> predict is the identity
    kf = ContactFilter([1.0, 2.0, 3.0], std=[0.1, 0.1, 0.1])
    before = kf.belief
    after = kf.predict()
    np.testing.assert_array_equal(after.mean, before.mean)
    np.testing.assert_array_equal(after.cov, before.cov)


def test_general_H_partial_measurement():
    # observe only x and z of the contact position
    H = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    P = np.diag([0.04, 0.09, 0.16])
    R = np.diag([0.01, 0.04])
    kf = ContactFilter([0.0, 0.0, 0.0], cov=P, H=H, R=R)
    b = kf.update([0.5, -0.2])
    np.testing.assert_allclose(b.mean, [0.5 * 0.04 / 0.05, 0.0, -0.2 * 0.16 / 0.20], atol=1e-15)
    np.testing.assert_allclose(np.diag(b.cov), [0.04 * 0.01 / 0.05, 0.09, 0.16 * 0.04 / 0.20], atol=1e-15)
    # a correlated prior: the unobserved y axis is corrected through the correlation
    rng = np.random.default_rng(3)
    P = random_spd(rng, 0.2)
    kf = ContactFilter([0.0, 0.0, 0.0], cov=P, H=H, R=R)
    y = np.array([0.1, 0.3])
    b = kf.update(y)
    S = H @ P @ H.T + R
    K = P @ H.T @ np.linalg.inv(S)
    np.testing.assert_allclose(b.mean, K @ y, atol=1e-14)
    np.testing.assert_allclose(b.cov, P - K @ S @ K.T, atol=1e-14)
    with pytest.raises(ValueError, match=r"y must have shape \(2,\)"):
        kf.update([0.0, 0.0, 0.0])


def _state(kf):
    return json.dumps(kf.to_dict())


@pytest.mark.parametrize(
    "y, R, match",
    [
        ([np.nan, 0.0, 0.0], None, "y must be finite"),
        ([0.0, np.inf, 0.0], None, "y must be finite"),
        ([0.0, 0.0], None, r"y must have shape \(3,\)"),
        ([[0.0, 0.0, 0.0]], None, r"y must have shape \(3,\)"),
        ("abc", None, "y must be a numeric array"),
        ([0.0, 0.0, 0.0], np.diag([1.0, -1.0, 1.0]), "R must be symmetric positive definite"),
        ([0.0, 0.0, 0.0], np.array([[1.0, 0.5, 0], [0.0, 1, 0], [0, 0, 1]]), "R must be symmetric"),
        ([0.0, 0.0, 0.0], np.eye(2), r"R must have shape \(3, 3\)"),
        ([0.0, 0.0, 0.0], np.full((3, 3), np.nan), "R must be finite"),
    ],
)
def test_rejected_update_leaves_state_unchanged(y, R, match):
    kf = ContactFilter([0.1, 0.2, 0.3], std=[0.1, 0.1, 0.1])
    kf.update([0.1, 0.2, 0.25])
    before = _state(kf)
    with pytest.raises(ValueError, match=match):
        kf.update(y, R=R)
    assert _state(kf) == before
    assert kf.n_updates == 1


def test_rejected_predict_leaves_state_unchanged():
    kf = ContactFilter([0.1, 0.2, 0.3], std=[0.1, 0.1, 0.1], A=np.diag([1.0, 1.0, 0.0]))
    before = _state(kf)
    with pytest.raises(ValueError, match="predict: resulting covariance is not positive definite"):
        kf.predict()
    assert _state(kf) == before
    kf = ContactFilter([0.1, 0.2, 0.3], std=[0.1, 0.1, 0.1])
    with pytest.raises(ValueError, match=r"u must have shape \(3,\)"):
        kf.predict([1.0])
    with pytest.raises(ValueError, match="u must be finite"):
        kf.predict([1.0, np.nan, 0.0])
    assert _state(kf) == _state(ContactFilter([0.1, 0.2, 0.3], std=[0.1, 0.1, 0.1]))


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(), "exactly one of std"),
        (dict(std=[0.1] * 3, cov=np.eye(3)), "exactly one of std"),
        (dict(std=[0.1, 0.0, 0.1]), "std must be > 0"),
        (dict(std=[0.1, 0.1]), r"std must have shape \(3,\)"),
        (dict(cov=np.diag([1.0, 1.0, -1e-3])), "cov must be symmetric positive definite"),
        (dict(cov=np.diag([1.0, 1.0, 0.0])), "cov must be symmetric positive definite"),
        (dict(cov=[[1, 0.2, 0], [0, 1, 0], [0, 0, 1]]), "cov must be symmetric"),
        (dict(std=[0.1] * 3, Q=-np.eye(3)), "Q must be symmetric positive semi-definite"),
        (dict(std=[0.1] * 3, R=np.zeros((3, 3))), "R must be symmetric positive definite"),
        (dict(std=[0.1] * 3, H=np.ones((2, 2))), r"H must have shape \(m, 3\)"),
        (dict(std=[0.1] * 3, H=np.ones((2, 3)), R=np.eye(3)), r"R must have shape \(2, 2\)"),
        (dict(std=[0.1] * 3, A=np.eye(2)), r"A must have shape \(3, 3\)"),
        (dict(std=[0.1] * 3, B=np.ones((2, 1))), r"B must have shape \(3, k\)"),
    ],
)
def test_constructor_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ContactFilter([0.0, 0.0, 0.0], **kwargs)
    with pytest.raises(ValueError, match="mean must be finite"):
        ContactFilter([0.0, np.nan, 0.0], std=[0.1] * 3)


def test_serialisation_round_trip_and_copy():
    rng = np.random.default_rng(7)
    kf = ContactFilter(rng.normal(size=3), cov=random_spd(rng), Q=np.eye(3) * 1e-6, R=random_spd(rng, 0.01))
    kf.update(rng.normal(size=3))
    restored = ContactFilter.from_dict(json.loads(json.dumps(kf.to_dict())))
    assert restored.to_dict() == kf.to_dict()
    y = rng.normal(size=3)
    np.testing.assert_array_equal(restored.update(y).mean, kf.update(y).mean)
    c = kf.copy()
    c.update([9.0, 9.0, 9.0])
    assert c.n_updates == kf.n_updates + 1
    assert not np.allclose(c.belief.mean, kf.belief.mean)
    with pytest.raises(ValueError, match="missing keys"):
        ContactFilter.from_dict({"mean": [0, 0, 0]})


def test_belief_is_immutable_and_validated():
    b = Belief([0.0, 0.0, 0.0], np.diag([0.01, 0.04, 0.09]))
    np.testing.assert_allclose(b.std, [0.1, 0.2, 0.3])
    with pytest.raises(ValueError):
        b.mean[0] = 1.0
    with pytest.raises(ValueError, match="cov must be symmetric positive definite"):
        Belief([0, 0, 0], -np.eye(3))
    assert Belief.from_dict(b.to_dict()).to_dict() == b.to_dict()


# ----------------------------------------------------------------------------- region
@given(st.floats(1e-6, 1.0 - 1e-9))
def test_lambda_is_the_chi2_quantile_with_three_degrees_of_freedom(c):
    assert confidence_to_lambda(c) == float(stats.chi2.ppf(c, 3))


def test_lambda_values():
    assert confidence_to_lambda(0.95) == pytest.approx(7.8147, abs=1e-4)
    assert confidence_to_lambda(0.5) == pytest.approx(2.3660, abs=1e-4)
    assert confidence_to_lambda(0.99) == pytest.approx(11.3449, abs=1e-4)
    for bad in (0.0, 1.0, -0.1, 1.5, np.nan, "x", None):
        with pytest.raises(ValueError, match="confidence"):
            confidence_to_lambda(bad)


def test_mahalanobis_numbers_and_shapes():
    b = Belief([1.0, 2.0, 3.0], np.diag([0.01, 0.04, 0.09]))
    assert mahalanobis_sq([1.1, 2.0, 3.0], b) == pytest.approx(1.0, abs=1e-12)
    d2 = mahalanobis_sq([[1.0, 2.4, 3.0], [1.0, 2.0, 2.4], [1.1, 2.2, 3.3]], b)
    np.testing.assert_allclose(d2, [4.0, 4.0, 3.0], atol=1e-12)
    assert in_region([1.1, 2.0, 3.0], b, 1.0 + 1e-9).shape == ()
    np.testing.assert_array_equal(in_region([[1.0, 2.0, 3.0], [2.0, 2.0, 3.0]], b, 7.8), [True, False])
    with pytest.raises(ValueError, match=r"points must have shape \(3,\) or \(N, 3\)"):
        mahalanobis_sq([1.0, 2.0], b)
    with pytest.raises(ValueError, match="lam must be > 0"):
        in_region([1.0, 2.0, 3.0], b, -1.0)
    with pytest.raises(ValueError, match="belief must be a Belief"):
        mahalanobis_sq([1.0, 2.0, 3.0], "not a belief")


@settings(max_examples=60, deadline=None, database=None, derandomize=True)
@given(seeds, st.floats(0.05, 0.999))
def test_ellipsoid_surface_has_mahalanobis_lambda(seed, confidence):
    rng = np.random.default_rng(seed)
    b = Belief(rng.normal(size=3), random_spd(rng, rng.uniform(0.01, 0.5), cond=rng.uniform(1, 1e3)))
    lam = confidence_to_lambda(confidence)
    e = ellipsoid(b, lam)
    assert np.linalg.det(e.rotation) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(e.rotation.T @ e.rotation, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(quat_to_matrix(e.quat_wxyz), e.rotation, atol=1e-12)
    n = rng.normal(size=(20, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    surface = e.center + (e.rotation @ (e.semi_axes * n).T).T
    np.testing.assert_allclose(mahalanobis_sq(surface, b), lam, rtol=1e-9)
    inside = e.center + 0.999 * (e.rotation @ (e.semi_axes * n).T).T
    assert np.all(in_region(inside, b, lam))


def test_ellipsoid_axis_aligned():
    b = Belief([0.0, 0.0, 0.5], np.diag([0.09, 0.01, 0.04]))
    e = ellipsoid(b, 4.0)
    np.testing.assert_allclose(e.semi_axes, [0.2, 0.4, 0.6], atol=1e-12)  # ascending
    np.testing.assert_allclose(np.abs(e.rotation), [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)


@pytest.mark.parametrize("radius, offset", [(0.1, 0.0), (0.2, 0.05), (0.05, 0.049)])
def test_region_crossing_straight_line_through_sphere(radius, offset):
    # line x = -0.5 .. 0.5 (y = offset) through a sphere of radius r at the origin
    lam = 9.0
    sigma = radius / 3.0
    b = Belief([0.0, 0.0, 0.0], np.eye(3) * sigma**2)
    x = np.linspace(-0.5, 0.5, 10001)
    h = x[1] - x[0]
    path = np.column_stack([x, np.full_like(x, offset), np.zeros_like(x)])
    c = region_crossing(path, b, lam)
    half_chord = np.sqrt(radius**2 - offset**2)
    assert isinstance(c, Crossing)
    assert abs(x[c.enter] - (-half_chord)) <= h + 1e-12 and x[c.enter] >= -half_chord - 1e-12
    assert abs(x[c.exit] - half_chord) <= h + 1e-12 and x[c.exit] > half_chord - 1e-12
    # starting inside: enter == start; starting after the exit: never
    mid = int(np.argmin(np.abs(x)))
    assert region_crossing(path, b, lam, start=mid) == Crossing(mid, c.exit)
    assert region_crossing(path, b, lam, start=c.exit) == Crossing(None, None)
    assert region_crossing(path, b, lam, start=len(x)) == Crossing(None, None)
    # path that ends inside
    assert region_crossing(path[: mid + 1], b, lam) == Crossing(c.enter, None)


def test_region_crossing_miss_and_bad_start():
    b = Belief([0.0, 0.0, 0.0], np.eye(3) * 0.01**2)
    path = np.column_stack([np.linspace(-1, 1, 101), np.full(101, 0.5), np.zeros(101)])
    assert region_crossing(path, b, 7.8) == Crossing(None, None)
    for bad in (-1, 102, 1.5, True):
        with pytest.raises(ValueError, match="start must be an int"):
            region_crossing(path, b, 7.8, start=bad)
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\)"):
        region_crossing(path[0], b, 7.8)


def test_zigzag_region_shrinks_over_trials():
    """The paper's H1 story: a large initial covariance makes the first valley enter C."""
    table_z = 0.0
    z = np.concatenate([np.linspace(0.4, 0.15, 200), np.linspace(0.15, 0.4, 200), np.linspace(0.4, 0.0, 300)])
    path = np.column_stack([np.full_like(z, 0.5), np.zeros_like(z), z])
    valley_end = 400
    kf = ContactFilter([0.5, 0.0, 0.05], std=[0.175] * 3, R=np.eye(3) * 0.002**2)
    lam = confidence_to_lambda(0.95)
    assert region_crossing(path, kf.belief, lam).enter < valley_end  # trial 1: transition in the valley
    rng = np.random.default_rng(0)
    for _ in range(3):
        kf.update([0.5, 0.0, table_z] + rng.normal(scale=0.002, size=3))
    c = region_crossing(path, kf.belief, lam)
    assert c.enter > valley_end
    assert abs(z[c.enter] - table_z) < 0.02
