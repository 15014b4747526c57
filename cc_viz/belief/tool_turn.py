"""What a turn of the tool adds to a contact's belief: the tool point's calibration error, seen
at another orientation than the one the contact was met at, as a position uncertainty.

The plan's positions are those of the controlled point p (forward kinematics' tool-tip centre).
The tool touches at p + R r, r its offset in the tool frame: nominally r = 0 (a sphere's contact
point is its centre less the radius along the surface's normal, whatever its orientation), with a
calibration error delta ~ N(0, S_r) (the tool's length and offset; S_r = measurement_std_m^2 I,
the measurement model's term for "where FK puts the tip centre vs where it is",
``learning.MeasurementNoise.calibration_m``). To first order:

    tip = p + R r                        Cov(tip - p) = R S_r R^T
    tip = p + exp([dtheta]x) R r         d tip = -[R r]x dtheta, adds [R r]x S_theta [R r]x^T

for an orientation error dtheta (world frame, covariance S_theta). A belief learned from
detections holds where the controlled point is at contact with the orientation R_ref it was met
at: c - R_ref delta for the surface point c (the bias is learned, not noise). Met with the
orientation R, the controlled point is at c - R delta = (c - R_ref delta) + (R_ref - R) delta: the
mean stays, the covariance gains

    Cov((R - R_ref) delta) = D S_r D^T,  D = R - R_ref,

which for S_r = sigma^2 I and a turn by theta about the unit world axis a is
2 (1 - cos theta) sigma^2 (I - a a^T): (2 sin(theta / 2) sigma)^2 across the axis, nothing along
it, and nothing without a turn. The orientation tracking error's first-order term [R r]x S_theta
[R r]x^T vanishes with r = 0; its next term, dtheta x (R delta), is of order |delta| |dtheta|
(1 mm x 0.01 rad = 10 um, under the measurement model's 0.5 mm deflection) and is not modelled.

Pure numpy; no simulator imports.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from cc_viz.util.checks import finite_array


def tool_cov(calibration_m: float) -> np.ndarray:
    """S_r (3, 3) [m^2]: the tool point's calibration covariance in the tool frame, isotropic with
    the contact's calibration std ``calibration_m`` [m] (its ``measurement_std_m``)."""
    return float(calibration_m) ** 2 * np.eye(3)


def turn_covariance(R: Any, R_ref: Any, S_r: Any) -> np.ndarray:
    """D S_r D^T with D = R - R_ref per orientation: the covariance [m^2] a contact's belief, learned
    at the orientation R_ref, gains where the tool has the orientation R (module docstring).

    Args:
        R: (3, 3) or (N, 3, 3) the tool's orientations (rotation matrices, world frame).
        R_ref: (3, 3) the orientation the belief holds at.
        S_r: (3, 3) symmetric positive semi-definite calibration covariance, tool frame [m^2].

    Returns:
        (N, 3, 3) symmetric positive semi-definite covariances ((1, 3, 3) for one R).
    """
    Rs = finite_array(R, "R")
    Rs = Rs[None] if Rs.shape == (3, 3) else Rs
    if Rs.ndim != 3 or Rs.shape[1:] != (3, 3):
        raise ValueError(f"R must have shape (3, 3) or (N, 3, 3), got {Rs.shape}")
    D = Rs - finite_array(R_ref, "R_ref", (3, 3))
    out = D @ finite_array(S_r, "S_r", (3, 3)) @ np.swapaxes(D, 1, 2)
    return 0.5 * (out + np.swapaxes(out, 1, 2))  # exactly symmetric
