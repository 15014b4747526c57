"""plan.planning_belief: the region the plan tests is the belief's own where it is at least the
settle distance wide, and widened just to it where it is narrower (not the radii added in
quadrature on every axis)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cc_viz.belief import region
from cc_viz.planning import plan

LAM = region.confidence_to_lambda(0.95)


def radii(belief: region.Belief) -> np.ndarray:
    """The region's semi-axes [m], smallest first."""
    return np.sqrt(LAM * np.linalg.eigvalsh(belief.cov))


def test_a_converged_belief_wider_than_the_settle_distance_is_planned_as_it_is():
    # The changing family's steady state: std 2.24 mm (Q = 2 mm a trial), region radius 6.26 mm;
    # settling 0.1 s at 0.05 m/s is 5 mm. Added in quadrature the region was 8.0 mm.
    b = region.Belief(np.array([0.45, 0.0, 0.015]), (2.24e-3) ** 2 * np.eye(3))
    out = plan.planning_belief(b, 0.005, LAM)
    np.testing.assert_array_equal(out.cov, b.cov)
    assert abs(radii(out)[0] - 6.26e-3) < 1e-4


def test_only_the_axes_narrower_than_the_settle_distance_are_widened():
    b = region.Belief(np.zeros(3), np.diag([1e-4, 3e-3, 1e-2]) ** 2)
    out = plan.planning_belief(b, 0.005, LAM)
    np.testing.assert_allclose(np.sqrt(LAM * np.diag(out.cov)), [0.005, np.sqrt(LAM) * 3e-3, np.sqrt(LAM) * 1e-2],
                               rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(1e-5, 0.05), min_size=3, max_size=3), st.floats(0.0, 0.02), st.floats(-1.0, 1.0))
def test_every_radius_is_the_larger_of_the_beliefs_and_the_floor(stds, floor, corr):
    s = np.array(stds)
    c = np.diag(s**2)
    c[0, 1] = c[1, 0] = 0.9 * corr * s[0] * s[1]  # correlated, still positive definite
    b = region.Belief(np.zeros(3), c)
    out = plan.planning_belief(b, floor, LAM)
    np.testing.assert_allclose(radii(out), np.maximum(radii(b), floor), rtol=1e-9, atol=1e-12)
    assert np.all(np.linalg.eigvalsh(out.cov - b.cov) >= -1e-15 * np.max(s**2))  # never narrower
