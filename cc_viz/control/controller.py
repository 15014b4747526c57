"""Task-space hybrid force-motion impedance control (paper Eqs. 2, 3) and controller blending (Eq. 6):
the gains and the activation ramp. The law itself runs inside the compiled step
(``kernels.law_torque``, ``kernels.control``), from the arm's terms MuJoCo computes:

    h_c = Lambda P xdd_d + (Jbar^T (C qd + g) - Lambda Jdot qd) + Kp dx + Kd dxd + h_ff
    u   = J^T h_c + (I - J^T Jbar^T) tau_posture,   clipped to the Panda's torque limits

Gains are true stiffness (Kp in N/m and Nm/rad, as in the paper); damping comes from a damping
ratio and the task-space inertia, Kd_i = 2 zeta sqrt(Kp_i Lambda_ii). Translational axes selected
for force control track a target force instead of a position: feed-forward force + proportional
and small integral correction on the measured force + damping.

The default controller and the transition-phase controller are the same law with different gains
(``Impedance``); the step blends their outputs, u = (1 - alpha) u1 + alpha u2, alpha from the
trial's ``Activation``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cc_viz.control.fast import kernels
from cc_viz.model import robot
from cc_viz.util.checks import finite_float


@dataclass(frozen=True)
class Impedance:
    """Diagonal task-space impedance.

    Attributes:
        stiffness: (6,) [N/m, N/m, N/m, Nm/rad, Nm/rad, Nm/rad], world axes.
        damping_ratio: zeta; Kd_i = 2 zeta sqrt(Kp_i Lambda_ii).
    """

    stiffness: tuple[float, ...] = (2000.0, 2000.0, 2000.0, 150.0, 150.0, 150.0)
    damping_ratio: float = 1.0

    def __post_init__(self):
        # Plain-Python checks: the trial builds a scaled Impedance every control step.
        try:
            k = [] if isinstance(self.stiffness, str) else [float(x) for x in self.stiffness]
        except (TypeError, ValueError):
            k = []
        if len(k) != 6 or not all(0.0 < x < math.inf for x in k):
            raise ValueError(f"stiffness must be 6 positive finite numbers [N/m x3, Nm/rad x3], got {self.stiffness}")
        finite_float(self.damping_ratio, "damping_ratio", positive=True)
        k_array = np.array(k)
        k_array.flags.writeable = False
        object.__setattr__(self, "stiffness_array", k_array)  # (6,) for the control law; not a field

    def scaled(self, translation_scale: float) -> "Impedance":
        """The same impedance with the translational stiffness multiplied by a factor."""
        k = self.stiffness_array.copy()
        k[:3] *= translation_scale
        return Impedance(tuple(k.tolist()), self.damping_ratio)


#: The transition-phase controller's fixed low gains Kp*, Kd* (paper Sec. 5.2).
TRANSITION_IMPEDANCE = Impedance(stiffness=(300.0, 300.0, 300.0, 60.0, 60.0, 60.0), damping_ratio=1.0)


@dataclass(frozen=True)
class ForceGains:
    """Force-control gains along the force-controlled axes.

    Attributes:
        kp: proportional gain on the force error [N/N].
        ki: integral gain [1/s] (small: removes the steady-state error).
        damping_ns_per_m: velocity damping along force axes [N s/m] (no motion target there).
        integral_limit_n: anti-windup bound on the integral term [N].
    """

    kp: float = 0.3
    ki: float = 8.0
    damping_ns_per_m: float = 40.0
    integral_limit_n: float = 15.0


def law_record(impedance: Impedance, posture: np.ndarray, force_gains: ForceGains = ForceGains(),
               posture_stiffness: float = 10.0, posture_damping: float = 2.0) -> np.ndarray:
    """One law's constants as the compiled step reads them (a ``kernels.LAW`` record, its force
    integral zero). posture: (7,) joint angles [rad] the null-space term pulls towards;
    posture_stiffness [Nm/rad], posture_damping [Nm s/rad]."""
    L = np.zeros((), kernels.LAW)
    L["stiffness"], L["zeta"] = impedance.stiffness_array, impedance.damping_ratio
    L["kp"], L["ki"], L["damping"] = force_gains.kp, force_gains.ki, force_gains.damping_ns_per_m
    L["integral_limit"], L["posture_k"], L["posture_d"] = force_gains.integral_limit_n, posture_stiffness, posture_damping
    L["posture"], L["tau_low"], L["tau_high"] = posture, -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM
    return L


class Activation:
    """Controller activation alpha in [0, 1] (Eq. 6) as a linear ramp between two levels: a trial's
    ``alpha``, which its policy sets and ramps. Its numbers live in the step's state (the fields
    a0, a1, t0 and ramp of a ``kernels.STEP`` record), which the compiled step reads every step."""

    def __init__(self, state=None) -> None:
        self._s = np.zeros((), kernels.STEP) if state is None else state

    a0 = property(lambda self: float(self._s["a0"]))
    a1 = property(lambda self: float(self._s["a1"]))
    t0 = property(lambda self: float(self._s["t0"]))
    T = property(lambda self: float(self._s["ramp"]))

    def value(self, t: float) -> float:
        s = self._s
        return float(kernels.ramp_value(s["a0"], s["a1"], s["t0"], s["ramp"], float(t)))

    def ramp(self, t: float, target: float, duration: float) -> None:
        s = self._s
        s["a0"], s["a1"], s["t0"], s["ramp"] = self.value(t), target, t, max(duration, 0.0)

    def set(self, target: float, t: float = 0.0) -> None:
        s = self._s
        s["a0"] = s["a1"] = target
        s["t0"], s["ramp"] = t, 0.0
