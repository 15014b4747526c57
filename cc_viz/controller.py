"""Task-space hybrid force-motion impedance control (paper Eqs. 2, 3) and controller blending (Eq. 6).

    h_c = Lambda xdd_d + Gamma xd_d + eta + Kp dx + Kd dxd + h_ff      (motion axes)
    u   = J^T h_c + (I - J^T Jbar^T) tau_posture,   clipped to the Panda's torque limits

Gains are true stiffness (Kp in N/m and Nm/rad, as in the paper); damping comes from a damping
ratio and the task-space inertia, Kd_i = 2 zeta sqrt(Kp_i Lambda_ii). Translational axes selected
for force control (world frame, or a given frame) track a target force instead of a position:
feed-forward force + proportional and small integral correction on the measured force + damping.

The default controller and the transition-phase controller are the same law with different
gains (``Impedance``); ``blend`` mixes their outputs, u = (1 - alpha) u1 + alpha u2.

``compute`` runs the law as one compiled kernel (``kernels.osc_torque``); ``compute_reference`` is
the same law in numpy, written to be read, and the reference tests hold ``compute`` to.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from cc_viz import robot
from cc_viz.checks import finite_float
from cc_viz.fast import kernels
from cc_viz.dynamics import Terms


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


@dataclass
class Reference:
    """What the end-effector should do at one instant (world frame).

    Attributes:
        position: (3,) [m]; rotation: (3, 3) world <- ee.
        velocity: (6,) [m/s; rad/s]; acceleration: (6,) [m/s^2; rad/s^2].
        force_axes: (3,) bool, translational axes under force control.
        force_n: (3,) force the tool should apply on the environment along those axes [N].
        frame: (3, 3) rotation whose columns are the axes force_axes refers to (default world).
    """

    position: np.ndarray
    rotation: np.ndarray
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(6))
    acceleration: np.ndarray = field(default_factory=lambda: np.zeros(6))
    force_axes: np.ndarray = field(default_factory=lambda: np.zeros(3, dtype=bool))
    force_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    frame: np.ndarray = field(default_factory=lambda: np.eye(3))


def pose_error(p_d: np.ndarray, R_d: np.ndarray, p: np.ndarray, R: np.ndarray) -> np.ndarray:
    """(6,) pose error [m; rad]: position difference and the rotation vector of R_d R^T (world)."""
    return np.concatenate([p_d - p, pin.log3(R_d.dot(R.T))])


class TaskSpaceController:
    """One instance of the law with its own force-integral state.

    Args:
        impedance: the stiffness and damping ratio used when none is passed to ``compute``.
        force_gains: gains on force-controlled axes.
        posture: (7,) joint angles [rad] the null-space term pulls towards.
        posture_stiffness: [Nm/rad]; posture_damping: [Nm s/rad].
    """

    def __init__(self, impedance: Impedance = Impedance(), force_gains: ForceGains = ForceGains(),
                 posture: np.ndarray = robot.Q_READY, posture_stiffness: float = 10.0,
                 posture_damping: float = 2.0):
        self.impedance = impedance
        self.force_gains = force_gains
        self.posture = np.asarray(posture, dtype=float)
        self.posture_stiffness = posture_stiffness
        self.posture_damping = posture_damping
        self.force_integral = np.zeros(3)
        self._params_of: tuple | None = None  # what self._params (kernels.control_params) was made from

    def reset(self) -> None:
        self.force_integral[:] = 0.0

    def compute(self, terms: Terms, q: np.ndarray, qd: np.ndarray, ref: Reference, f_ext_world: np.ndarray,
                dt: float, impedance: Impedance | None = None, h_ff: np.ndarray | None = None,
                stiffness_scale: float = 1.0) -> np.ndarray:
        """Joint torques (7,) [Nm] for the reference at the current state (a new array).

        Args:
            terms: dynamics at (q, qd) from ``ArmDynamics.update``.
            f_ext_world: (3,) measured external force on the tool [N] (world); the tool applies
                -f_ext_world on the environment.
            dt: control period [s] (for the force integral).
            impedance: gains for this step (variable impedance); default ``self.impedance``.
            h_ff: (6,) feed-forward wrench [N; Nm] (e.g. cancelling predicted friction).
            stiffness_scale: factor on the translational stiffness for this step (variable
                impedance; the same as ``impedance.scaled(stiffness_scale)``, without building it).
        """
        imp = impedance or self.impedance
        # The constant parameters as one array for the kernel, packed again when one changes.
        key = (imp, self.force_gains, self.posture_stiffness, self.posture_damping)
        if key != self._params_of:
            self._params, self._params_of = self._pack_params(*key), key
        flat = terms.flat
        if flat is None:  # Terms not from ArmDynamics.update (e.g. update_reference)
            flat = _flat_terms(terms)
        u = np.empty(7)
        kernels.osc_torque(flat, q, qd, ref.position, ref.rotation, ref.velocity, ref.acceleration, ref.force_axes,
                           ref.force_n, ref.frame, f_ext_world, _ZERO6 if h_ff is None else h_ff, self._params,
                           float(stiffness_scale), float(dt), self.posture, self.force_integral, u)
        return u

    @staticmethod
    def _pack_params(imp: Impedance, g: ForceGains, posture_k: float, posture_d: float) -> np.ndarray:
        return kernels.control_params(imp.stiffness_array, float(imp.damping_ratio),
                                      [g.kp, g.ki, g.damping_ns_per_m, g.integral_limit_n], float(posture_k),
                                      float(posture_d), _TORQUE_LOW, _TORQUE_HIGH)

    def compute_reference(self, terms: Terms, q: np.ndarray, qd: np.ndarray, ref: Reference,
                          f_ext_world: np.ndarray, dt: float, impedance: Impedance | None = None,
                          h_ff: np.ndarray | None = None, stiffness_scale: float = 1.0) -> np.ndarray:
        """``compute`` in numpy (same arguments): the readable law, and what ``compute`` is tested against."""
        # ndarray.dot rather than @ throughout: the same BLAS call, a third of the Python overhead,
        # which is most of the cost at these sizes.
        imp = impedance or self.impedance
        k = imp.stiffness_array
        if stiffness_scale != 1.0:
            k = k.copy()
            k[:3] *= stiffness_scale
        kd = (2.0 * imp.damping_ratio) * np.sqrt(k * np.maximum(terms.Lambda.diagonal(), 1e-6))
        dx = pose_error(ref.position, ref.rotation, terms.p, terms.R)
        w = k * dx + kd * (ref.velocity - terms.xd)  # impedance wrench, to be projected on P
        if h_ff is not None:
            w += h_ff
        force_control = np.count_nonzero(ref.force_axes) > 0  # a third of .any()'s cost
        if not force_control:
            self.force_integral[:] = 0.0
            h = terms.Lambda.dot(ref.acceleration) + terms.Gamma.dot(ref.velocity) + terms.eta + w
        else:
            # S projects translations onto the force-controlled axes; P = diag(I - S, I) onto the
            # motion subspace.
            F = ref.frame
            S = (F * ref.force_axes).dot(F.T)  # F diag(axes) F^T
            P = _EYE6.copy()
            P[:3, :3] -= S
            # Inertial terms act on the motion subspace's targets but are not projected afterwards:
            # Lambda's off-diagonal part is what keeps a force axis still while others accelerate.
            h = terms.Lambda.dot(P.dot(ref.acceleration)) + terms.Gamma.dot(P.dot(ref.velocity)) + terms.eta + w
            g = self.force_gains
            err = S.dot(ref.force_n + f_ext_world)  # the tool applies -f_ext_world
            self.force_integral = S.dot(np.minimum(np.maximum(self.force_integral + (g.ki * dt) * err,
                                                              -g.integral_limit_n), g.integral_limit_n))
            # Along force axes: w is projected out; feed-forward force, force P+I terms and damping.
            h[:3] += S.dot(ref.force_n - g.damping_ns_per_m * terms.xd[:3] - w[:3]) + g.kp * err + self.force_integral
        # Null-space posture torque: u = J^T h + (I - J^T Jbar^T) tau0 keeps it from disturbing the task.
        tau0 = self.posture_stiffness * (self.posture - q) - self.posture_damping * qd
        u = terms.J.T.dot(h - terms.Jbar.T.dot(tau0)) + tau0
        u = np.where(np.isfinite(u), u, 0.0)
        return np.minimum(np.maximum(u, _TORQUE_LOW), _TORQUE_HIGH)


_EYE6 = np.eye(6)
_ZERO6 = np.zeros(6)  # writable, as every array the kernel gets (read-only ones compile again)
_TORQUE_LOW, _TORQUE_HIGH = -robot.TORQUE_LIMITS_NM, robot.TORQUE_LIMITS_NM


def _flat_terms(terms: Terms) -> np.ndarray:
    """Terms' arrays copied into the one flat array ``kernels.osc_torque`` takes."""
    n = terms.M.shape[0]
    flat = np.zeros(kernels.terms_length(n))
    for view, name in zip(kernels.terms_views(flat, n), Terms.__dataclass_fields__):
        view[...] = getattr(terms, name)
    return flat


class BlendedLaw:
    """A trial's control step as one compiled call (``kernels.control_step``): the arm's terms
    (``ArmDynamics.update``), the forward model's step and feed-forward (``ForwardModel.step``,
    ``feed_forward``), the default and the transition law (``TaskSpaceController.compute``, each
    only where its weight is not zero), blended by alpha (Eq. 6) and clipped (``blend``,
    ``clip_torque``). The same arithmetic in the same order as those, one after another (tests
    hold it to their references), without their ~15 calls' overhead. The controllers' force
    integrals become views of this law's buffer (their state, kept in one place).

    Args:
        dyn: the arm's dynamics (the terms are written into its buffers: ``terms`` after a step).
        default, transition: the two controllers (their gains and posture are read once, here).
        saturated_at: (7,) |torque| [Nm] at or above which a joint counts as saturated.
    """

    def __init__(self, dyn, default: TaskSpaceController, transition: TaskSpaceController,
                 saturated_at: np.ndarray):
        self.min_eig = float(dyn.min_eig)
        self._chain, self._terms_flat, self.terms = dyn.buffers()
        n = self.terms.M.shape[0]
        self._buf = np.zeros(kernels.law_length(n))
        (self._R, self._dir, self._axes, self._force, self._motion, frame, p1, p2, posture1, posture2, i1, i2,
         self.v_d, self.a_d, self.h_ff, self.f_hat, _, saturated) = kernels.law_views(self._buf, n)
        frame[...] = np.eye(3)
        for ctl, params, posture, integral in ((default, p1, posture1, i1), (transition, p2, posture2, i2)):
            params[...] = ctl._pack_params(ctl.impedance, ctl.force_gains, ctl.posture_stiffness,
                                           ctl.posture_damping)
            posture[...] = ctl.posture
            integral[...] = ctl.force_integral
            ctl.force_integral = integral
        saturated[...] = saturated_at
        self.u = np.zeros(n)  # this step's torques (overwritten by the next step)
        self._no_fm = (np.zeros((3, 1)), np.zeros((1, 1)), 1.0, np.zeros(6), False)  # typed as a model's

    def set_target(self, rotation: np.ndarray, direction: np.ndarray, force_axes: np.ndarray,
                   force_n: np.ndarray) -> None:
        """What holds for a segment and the contacts made: the orientation, the unit direction
        the path moves along, the force-controlled axes (bool (3,)) and their forces [N]."""
        self._R[...] = rotation
        self._dir[...] = direction
        self._axes[...] = force_axes
        self._motion[...] = ~np.asarray(force_axes, bool)
        self._force[...] = force_n

    def buffers(self) -> tuple:
        """(chain, min_eig, terms, law buffer, u, the no-forward-model tuple) as ``step`` passes
        them to ``kernels.control_step``: for a compiled loop that calls it itself."""
        return self._chain, self.min_eig, self._terms_flat, self._buf, self.u, self._no_fm

    def step(self, q: np.ndarray, qd: np.ndarray, p_d: np.ndarray, v_path: float, a_path: float,
             f_meas: np.ndarray, alpha: float, dt: float, fm: tuple | None = None, learn: bool = False,
             in_contact: bool = False) -> bool:
        """This step's torques into ``u``; True if one is saturated.

        Args:
            p_d: target position [m]; v_path, a_path: path speed [m/s] and acceleration
                [m/s^2] along the target's direction.
            f_meas: (3,) measured external force [N]; alpha: the transition law's weight.
            fm: ``ForwardModel.begin_step``'s tuple (None: no forward model, as the baselines).
            learn: whether the forward model learns this step; in_contact: whether earlier
                contacts are held (their predicted force is cancelled along the motion axes).
        """
        W, P, forgetting, adapt, trusted = self._no_fm if fm is None else fm
        return kernels.control_step(self._chain, self.min_eig, q, qd, self._terms_flat, self._buf, p_d,
                                    float(v_path), float(a_path), f_meas, float(alpha), float(dt), W, P, forgetting,
                                    adapt, fm is not None, bool(learn), bool(trusted), bool(in_contact), self.u)


def clip_torque(u: np.ndarray) -> np.ndarray:
    """Torques clipped to the Panda's limits [Nm]; non-finite values become zero (fail safe)."""
    out = np.empty(7)
    kernels.clip(u, _TORQUE_LOW, _TORQUE_HIGH, out)
    return out


def blend(u1: np.ndarray, u2: np.ndarray, alpha: float) -> np.ndarray:
    """Eq. 6: u = (1 - alpha) u1 + alpha u2, alpha clipped to [0, 1]."""
    a = min(max(float(alpha), 0.0), 1.0)
    return (1.0 - a) * u1 + a * u2


def blend_alpha(t_since_start: float, duration: float, towards_transition: bool) -> float:
    """Activation of the transition controller: alpha = t/T into it, 1 - t/T back out."""
    a = min(max(t_since_start / duration, 0.0), 1.0) if duration > 0 else 1.0
    return a if towards_transition else 1.0 - a


class Activation:
    """Controller activation alpha in [0, 1] (Eq. 6) as a linear ramp between two levels: a trial's
    ``alpha``, which its policy sets and ramps."""

    def __init__(self) -> None:
        self.a0, self.a1, self.t0, self.T = 0.0, 0.0, 0.0, 1.0

    def value(self, t: float) -> float:
        # blend_alpha(t - t0, T, True) written out, comparisons instead of min/max (the same floats,
        # NaN and -0.0 too): this runs every step.
        T, u = self.T, 1.0
        if T > 0:
            u = (t - self.t0) / T
            u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
        return self.a0 + (self.a1 - self.a0) * u

    def ramp(self, t: float, target: float, duration: float) -> None:
        self.a0, self.a1, self.t0, self.T = self.value(t), target, t, max(duration, 0.0)

    def set(self, target: float, t: float = 0.0) -> None:
        self.a0 = self.a1 = target
        self.t0, self.T = t, 0.0
