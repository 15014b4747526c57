"""Operational-space dynamics of the Panda from Pinocchio: J, Jdot, M, C, g -> Lambda, Gamma, eta.

One ``update(q, qd)`` per control step computes every term the controller needs. The arm is
redundant (J is 6x7), so the task-space terms use the dynamically consistent inverse
Jbar = M^-1 J^T Lambda (paper Eq. 3 with J^-1 -> Jbar):

    Lambda = (J M^-1 J^T)^-1,   Gamma = Jbar^T C Jbar - Lambda Jdot Jbar,   eta = Jbar^T g.

Near singularities J M^-1 J^T loses rank and Lambda would blow up; its eigenvalues are cut off
from below (``min_eig``) so Lambda stays bounded and finite.

Jacobians are LOCAL_WORLD_ALIGNED at the end-effector frame: rows [v; omega] in world axes, the
same convention as MuJoCo's [jacp; jacr] at the ``ee`` site.

``update`` is the fast path: one compiled kernel (``kernels.arm_terms``) with the model's numbers
read from the Pinocchio model, writing into arrays kept between steps. ``update_reference`` computes
the same terms with Pinocchio's own algorithms; tests hold the two together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from cc_viz import robot
from cc_viz.fast import kernels

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
# Raw LAPACK: for 6x6 matrices numpy.linalg's per-call overhead is several times the work. Not
# dpotri: its threaded OpenBLAS kernel stalls for milliseconds now and then on small matrices.
_dpotrf, _dtrtri = lapack.dpotrf, lapack.dtrtri


@dataclass
class Terms:
    """Dynamics terms at one state (``update``'s arrays are overwritten by its next call).

    Attributes:
        p: (3,) end-effector position [m], world.
        R: (3, 3) end-effector orientation, world <- ee.
        J, Jdot: (6, 7) end-effector Jacobian and its time derivative, rows [v; omega].
        M, Minv: (7, 7) joint-space inertia [kg m^2] and its inverse.
        C: (7, 7) Coriolis matrix; g: (7,) gravity torque [Nm]; h: (7,) C qd + g [Nm].
        Lambda: (6, 6) task-space inertia; Jbar: (7, 6) dynamically consistent inverse.
        Gamma: (6, 6) task-space Coriolis/centrifugal matrix; eta: (6,) gravity wrench.
        xd: (6,) end-effector twist [m/s; rad/s] = J qd.

    The Terms ``ArmDynamics.update`` returns also carry ``flat``: the one array (see
    ``kernels.terms_views``) all these are views of, which the control kernel takes instead (so
    change their values in place, not by assigning new arrays). Other Terms have flat None.
    """

    p: np.ndarray
    R: np.ndarray
    J: np.ndarray
    Jdot: np.ndarray
    M: np.ndarray
    Minv: np.ndarray
    C: np.ndarray
    g: np.ndarray
    h: np.ndarray
    Lambda: np.ndarray
    Jbar: np.ndarray
    Gamma: np.ndarray
    eta: np.ndarray
    xd: np.ndarray
    flat = None  # not a dataclass field (no annotation): set on update's Terms only


class ArmDynamics:
    """Pinocchio model of the arm and the task-space terms at its end-effector.

    Args:
        min_eig: lower cut-off for the eigenvalues of J M^-1 J^T [1/kg], bounding Lambda near
            singular poses (Lambda's eigenvalues never exceed 1/min_eig).
    """

    def __init__(self, min_eig: float = 1e-3):
        self.model = robot.pinocchio_model()
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(robot.EE_FRAME)
        self.min_eig = float(min_eig)
        self._max_task_inertia = 1.0 / self.min_eig if self.min_eig > 0 else np.inf
        self._flat = None  # the kernel's buffers, made at the first update (kernels imports numba)

    def _make_buffers(self) -> None:
        """The kernel's input and output as one flat array each (fewer arguments to pass): the
        model's numbers, and the terms, whose Terms' arrays are views of it (``Terms.flat``)."""
        nv = self.model.nv
        self._chain = np.zeros(kernels.chain_length(nv))
        for view, values in zip(kernels.chain_views(self._chain, nv), _chain_parameters(self.model, self.frame_id)):
            view[...] = values
        self._flat = np.zeros(kernels.terms_length(nv))
        self._terms = Terms(*kernels.terms_views(self._flat, nv))
        self._terms.flat = self._flat

    def buffers(self) -> tuple[np.ndarray, np.ndarray, Terms]:
        """(chain parameters, flat terms buffer, the Terms viewing it): for a compiled step that
        computes the terms itself (``kernels.control_step``); ``update`` writes the same arrays."""
        if self._flat is None:
            self._make_buffers()
        return self._chain, self._flat, self._terms

    def update(self, q: np.ndarray, qd: np.ndarray) -> Terms:
        """All terms at joint angles q [rad] and velocities qd [rad/s], both (7,).

        The returned Terms and its arrays are reused: the next call overwrites them (copy what
        must outlive a step). A state where M is not positive definite (non-finite q) gives NaN
        terms, which the controller turns into zero torque.
        """
        if self._flat is None:
            self._make_buffers()
        kernels.arm_terms(self._chain, self.min_eig, q, qd, self._flat)  # NaN terms if M is not PD
        return self._terms

    def update_reference(self, q: np.ndarray, qd: np.ndarray) -> Terms:
        """``update`` computed by Pinocchio's algorithms (fresh arrays): the reference it is tested
        against."""
        model, data, fid = self.model, self.data, self.frame_id
        pin.computeJointJacobiansTimeVariation(model, data, q, qd)  # also does forward kinematics
        pin.updateFramePlacements(model, data)
        J = pin.getFrameJacobian(model, data, fid, _LWA)
        Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
        # The Python bindings return fresh, full symmetric copies (not views of data): no
        # symmetrising or .copy() needed. computeMinverse (articulated-body) is cheaper than inv(M).
        M = pin.crba(model, data, q)
        Minv = pin.computeMinverse(model, data, q)
        C = pin.computeCoriolisMatrix(model, data, q, qd)
        g = pin.computeGeneralizedGravity(model, data, q)
        # ndarray.dot rather than @: the same BLAS call with a third of the Python overhead.
        MinvJt = Minv.dot(J.T)
        Lambda = self._task_inertia(J.dot(MinvJt))
        Jbar = MinvJt.dot(Lambda)
        Gamma = (Jbar.T.dot(C) - Lambda.dot(Jdot)).dot(Jbar)
        placement = data.oMf[fid]
        return Terms(
            p=placement.translation.copy(), R=placement.rotation.copy(), J=J, Jdot=Jdot, M=M, Minv=Minv,
            C=C, g=g, h=C.dot(qd) + g, Lambda=Lambda, Jbar=Jbar, Gamma=Gamma, eta=Jbar.T.dot(g), xd=J.dot(qd),
        )

    def _task_inertia(self, Lambda_inv: np.ndarray) -> np.ndarray:
        """Lambda = (J M^-1 J^T)^-1 with the eigenvalues of J M^-1 J^T cut off below min_eig.

        Away from singularities no eigenvalue is near the cut-off and a Cholesky inverse gives the
        same matrix at a fraction of an eigendecomposition's cost. trace(Lambda) bounds Lambda's
        largest eigenvalue, so trace <= 1/min_eig proves the cut-off inactive; otherwise (or if
        the factorisation fails, or on NaN) the eigendecomposition applies the cut-off. Both end
        in a product X X^T, which numpy computes exactly symmetric.
        """
        U, info = _dpotrf(Lambda_inv)  # Lambda_inv = U^T U, U upper triangular
        if info == 0:
            U_inv, info = _dtrtri(U)
            if info == 0:
                Lambda = U_inv.dot(U_inv.T)
                if Lambda.trace() <= self._max_task_inertia:
                    return Lambda
        w, V = np.linalg.eigh(0.5 * (Lambda_inv + Lambda_inv.T))
        X = V / np.sqrt(np.maximum(w, self.min_eig))
        return X.dot(X.T)

    def forward(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """End-effector position (3,) [m] and rotation (3, 3) at joint angles q [rad]."""
        pin.framesForwardKinematics(self.model, self.data, q)
        placement = self.data.oMf[self.frame_id]
        return placement.translation.copy(), placement.rotation.copy()

    def solve_ik(self, p_target: np.ndarray, R_target: np.ndarray, q0: np.ndarray = robot.Q_READY,
                 iters: int = 200, tol: float = 1e-6) -> tuple[np.ndarray, float]:
        """Joint angles reaching a pose by damped least squares, staying near q0 in the null space.

        Returns:
            (q, err): the joint angles (7,) within the joint limits and the remaining pose error
            (position [m] + orientation [rad] norm); err > tol means the pose is out of reach.
        """
        model, data, fid = self.model, self.data, self.frame_id
        q = np.array(q0, dtype=float)
        lo, hi = model.lowerPositionLimit, model.upperPositionLimit
        err = np.inf
        for _ in range(iters):
            pin.framesForwardKinematics(model, data, q)
            placement = data.oMf[fid]
            e = np.concatenate([p_target - placement.translation,
                                pin.log3(R_target @ placement.rotation.T)])
            err = float(np.linalg.norm(e))
            if err < tol:
                break
            J = pin.computeFrameJacobian(model, data, q, fid, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
            JJt = J @ J.T + 1e-6 * np.eye(6)
            dq = J.T @ np.linalg.solve(JJt, e)
            N = np.eye(7) - J.T @ np.linalg.solve(JJt, J)
            q = np.clip(q + dq + 0.1 * N @ (q0 - q), lo, hi)
        return q, err

    def solve_ik_seeded(self, p_target: np.ndarray, R_target: np.ndarray,
                        tol: float = 1e-6) -> tuple[np.ndarray, float]:
        """``solve_ik`` from several seeds (see ``ik_seeds``); the first that converges, else the best."""
        best_q, best = None, np.inf
        for q0 in ik_seeds(p_target):
            q, err = self.solve_ik(p_target, R_target, q0=q0, tol=tol)
            if err < best:
                best_q, best = q, err
            if best < tol:
                break
        return best_q, best


def _chain_parameters(model, frame_id: int) -> tuple[np.ndarray, ...]:
    """The numbers ``kernels.arm_terms`` needs, from a Pinocchio model of a serial chain of
    revolute joints (as the Panda is): placements, axes, body inertias, end-effector frame, gravity."""
    axes = {"JointModelRX": (1.0, 0.0, 0.0), "JointModelRY": (0.0, 1.0, 0.0), "JointModelRZ": (0.0, 0.0, 1.0)}
    n = model.njoints - 1
    if model.nq != n or model.nv != n or list(model.parents)[1:] != list(range(n)):
        raise ValueError("ArmDynamics needs a serial chain of 1-DoF joints")
    joints = list(model.joints)[1:]
    if any(j.shortname() not in axes for j in joints):
        raise ValueError(f"ArmDynamics needs revolute joints about x, y or z, got {[j.shortname() for j in joints]}")
    frame = model.frames[frame_id]
    if frame.parentJoint != n:
        raise ValueError("the end-effector frame must be on the last joint")
    placements, inertias = list(model.jointPlacements)[1:], list(model.inertias)[1:]
    return (np.array([m.rotation for m in placements]), np.array([m.translation for m in placements]),
            np.array([axes[j.shortname()] for j in joints]), np.array([I.mass for I in inertias]),
            np.array([I.lever for I in inertias]), np.array([I.inertia for I in inertias]),
            np.array(frame.placement.rotation), np.array(frame.placement.translation),
            np.array(model.gravity.linear))


def ik_seeds(p: np.ndarray) -> list[np.ndarray]:
    """Initial guesses for the IK: the ready pose, then turned towards p, then elbow variants.

    ``solve_ik`` (damped least squares, no step limit) can stall at joint limits from one seed
    for poses that are easily reached from another, so one seed is not enough.
    """
    yaw = float(np.arctan2(p[1], p[0]))
    seeds = [robot.Q_READY.copy()]
    for d2, d4 in ((0.0, 0.0), (0.3, 0.3), (-0.3, -0.3), (0.5, 0.8)):
        q = robot.Q_READY.copy()
        q[0], q[1], q[3] = yaw, q[1] + d2, q[3] + d4
        seeds.append(q)
    return seeds
