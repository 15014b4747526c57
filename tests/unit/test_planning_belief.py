"""plan.planning_belief: the region the plan tests is the belief's own unless its smallest radius
is under the settle distance, and then widened just to it (not the radii added in quadrature)."""

import numpy as np
from hypothesis import given, settings, strategies as st

from cc_viz.belief import prediction
from cc_viz.planning import plan

LAM = 7.81  # chi2.ppf(0.95, 3)


def radii(belief: prediction.Belief) -> np.ndarray:
    """The region's semi-axes [m], smallest first."""
    return np.sqrt(LAM * np.linalg.eigvalsh(belief.cov))


def test_a_converged_belief_wider_than_the_settle_distance_is_planned_as_it_is():
    # three_contacts-like steady state: std 2.24 mm (Q = 2 mm per trial), region radius 6.3 mm;
    # settling 0.1 s at 0.05 m/s is 5 mm. Added in quadrature the region was 8.0 mm.
    b = prediction.Belief(np.array([0.45, 0.0, 0.015]), (2.24e-3) ** 2 * np.eye(3))
    out = plan.planning_belief(b, 0.005, LAM)
    np.testing.assert_array_equal(out.cov, b.cov)
    assert abs(radii(out)[0] - 6.26e-3) < 1e-4


def test_a_tight_belief_is_widened_to_the_settle_distance_exactly():
    b = prediction.Belief(np.zeros(3), np.diag([1e-4, 3e-3, 1e-2]) ** 2)
    out = plan.planning_belief(b, 0.005, LAM)
    r = radii(out)
    assert abs(r[0] - 0.005) < 1e-12
    assert np.all(np.linalg.eigvalsh(out.cov - b.cov) >= -1e-18)  # never narrower than the belief


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(1e-5, 0.05), min_size=3, max_size=3), st.floats(0.0, 0.02),
       st.floats(-1.0, 1.0))
def test_the_smallest_radius_is_the_larger_of_the_beliefs_and_the_floor(stds, floor, corr):
    s = np.array(stds)
    c = np.diag(s**2)
    c[0, 1] = c[1, 0] = 0.9 * corr * s[0] * s[1]  # correlated, still positive definite
    b = prediction.Belief(np.zeros(3), c)
    out = plan.planning_belief(b, floor, LAM)
    assert np.isclose(radii(out)[0], max(radii(b)[0], floor), rtol=1e-9, atol=1e-12)
