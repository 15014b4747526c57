"""cc_viz.model.rotations (MuJoCo's quaternion routines) against the hand-written formulas they replaced."""

import numpy as np
from hypothesis import given, strategies as st

from cc_viz.model import rotations


def old_quat_to_matrix(q):
    """The formula task.py and trial.py used before (wxyz, normalised first)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


quats = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda q: np.linalg.norm(q) > 1e-3)


@given(quats)
def test_quat_to_matrix_matches_the_old_formula(q):
    np.testing.assert_allclose(rotations.quat_to_matrix(q), old_quat_to_matrix(q), atol=1e-14)


@given(quats)
def test_matrix_to_quat_inverts_with_w_nonnegative(q):
    R = old_quat_to_matrix(q)
    p = rotations.matrix_to_quat(R)
    assert p[0] >= 0.0 and abs(np.linalg.norm(p) - 1.0) < 1e-12
    u = np.asarray(q, float) / np.linalg.norm(q)
    assert min(np.abs(p - u).max(), np.abs(p + u).max()) < 1e-12  # q and -q are the same rotation
    np.testing.assert_allclose(rotations.quat_to_matrix(p), R, atol=1e-12)


def test_tool_down():
    np.testing.assert_array_equal(rotations.quat_to_matrix([0, 1, 0, 0]), np.diag([1.0, -1.0, -1.0]))
    np.testing.assert_array_equal(rotations.matrix_to_quat(np.diag([1.0, -1.0, -1.0])), [0, 1, 0, 0])
