"""The arm's Pinocchio model (the one URDF): forward kinematics of the encoders and IK.

The control law's dynamics (M, the bias forces, J, Jdot) come from MuJoCo's own computation of each
step (``kernels.arm_terms``); Pinocchio, loading the same URDF, is the independent reference the
tests hold them to, and gives the model's constants (``min_eig``), forward kinematics and IK.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from cc_viz.model import robot


class ArmDynamics:
    """Pinocchio model of the arm: forward kinematics and IK at its end-effector frame.

    Args:
        min_eig: lower cut-off for the eigenvalues of J M^-1 J^T [1/kg], bounding Lambda near
            singular poses (Lambda's eigenvalues never exceed 1/min_eig).
    """

    def __init__(self, min_eig: float = 1e-3):
        self.model = robot.pinocchio_model()
        self.data = self.model.createData()
        self.frame_id = self.model.getFrameId(robot.EE_FRAME)
        self.min_eig = float(min_eig)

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
