"""Test references and a rig for the compiled step (``cc_viz.control.kernels``).

- ``mujoco_terms``: the arm's terms the step computes from MuJoCo (``kernels.arm_terms`` after
  ``mj_step1``) at any state;
- ``pinocchio_terms``: the same terms from Pinocchio's algorithms and their textbook definitions
  (the independent reference);
- ``reference_law``: Eqs. 2-3 in numpy with the full 6x6 projection, as controller.py states it;
- ``Rig``: the compiled step driven with a reference given step by step (no trial, no detector),
  for closed-loop tests of the law.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pinocchio as pin

from cc_viz.control import detection, kernels
from cc_viz.control.controller import TRANSITION_IMPEDANCE, Impedance, law_record
from cc_viz.control.forward_model import ForwardModel, WrenchModel
from cc_viz.trial.records import Recorder
import step_calls

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def mujoco_terms(sim, q, qd, min_eig=1e-3) -> dict:
    """The step's terms (``kernels.TERMS`` fields as arrays) at joint state (q, qd); sets the state."""
    sim.data.qpos[:7], sim.data.qvel[:7] = q, qd
    mujoco.mj_step1(sim.model, sim.data)
    st, T = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)
    st[0]["qd"], st[0]["min_eig"] = qd, min_eig
    ok = step_calls.arm_terms(sim.compiled(), st, T[0])
    out = {k: T[0][k].copy() for k in kernels.TERMS.names}
    out["ok"] = ok
    return out


def pinocchio_terms(dyn, q, qd, min_eig=None) -> dict:
    """J, Jdot, M, C, g by Pinocchio; Lambda, Jbar, the bias wrench by their definitions."""
    model, data, fid = dyn.model, dyn.data, dyn.frame_id
    min_eig = dyn.min_eig if min_eig is None else min_eig
    pin.computeJointJacobiansTimeVariation(model, data, q, qd)
    pin.updateFramePlacements(model, data)
    J = pin.getFrameJacobian(model, data, fid, _LWA)
    Jdot = pin.getFrameJacobianTimeVariation(model, data, fid, _LWA)
    M = pin.crba(model, data, q)
    C = pin.computeCoriolisMatrix(model, data, q, qd)
    g = pin.computeGeneralizedGravity(model, data, q)
    Minv = np.linalg.inv(M)
    w, V = np.linalg.eigh(J @ Minv @ J.T)
    Lambda = (V / np.maximum(w, min_eig)) @ V.T
    Jbar = Minv @ J.T @ Lambda
    placement = data.oMf[fid]
    return dict(p=placement.translation.copy(), R=placement.rotation.copy(), J=J, Jdot=Jdot, M=M, C=C, g=g,
                h=C @ qd + g, Lambda=Lambda, Jbar=Jbar, xd=J @ qd, bias=Jbar.T @ (C @ qd + g) - Lambda @ Jdot @ qd)


def reference_law(L, s, T, scale=1.0):
    """Eqs. 2-3 for one law (a LAW record, its integral not changed) at the step state s (a STEP
    record: p_ref, R_d, v_d, a_d, force_axes, force_n, frame, f_meas, h_ff, q, qd, dt) with terms
    T (a dict): (torques, the force integral after)."""
    k = L["stiffness"].copy()
    k[:3] *= scale
    inertia = np.diag(T["Lambda"]).copy()
    inertia[3:] = np.minimum(inertia[3:], kernels.ROT_DAMPED_INERTIA)  # critical up to the cap only
    kd = 2.0 * L["zeta"] * np.sqrt(k * np.clip(inertia, 1e-6, None))
    F = s["frame"]
    S = F @ np.diag(s["force_axes"]) @ F.T   # each axis weighted (a released contact's fades)
    S_on = F @ np.diag(s["force_axes"] != 0) @ F.T
    P = np.eye(6)
    P[:3, :3] -= S
    dx = np.r_[s["p_ref"] - T["p"], pin.log3(s["R_d"] @ T["R"].T)]
    h = T["Lambda"] @ (P @ s["a_d"]) + T["bias"] + P @ (k * dx + kd * (s["v_d"] - T["xd"]) + s["h_ff"])
    integral = np.zeros(3)
    if s["force_axes"].any():
        err = S @ (s["force_n"] + s["f_meas"])
        integral = S_on @ np.clip(L["integral"] + L["ki"] * err * s["dt"], -L["integral_limit"], L["integral_limit"])
        h[:3] += S @ s["force_n"] + L["kp"] * err + S @ integral - L["damping"] * (S @ T["xd"][:3])
    tau0 = L["posture_k"] * (L["posture"] - s["q"]) - L["posture_d"] * s["qd"] + T["h"]  # + h's null-space part
    u = T["J"].T @ h + tau0 - T["J"].T @ (T["Jbar"].T @ tau0)
    u = np.where(np.isfinite(u), u, 0.0)
    return np.clip(u, L["tau_low"], L["tau_high"]), integral


def _ro(a):
    a = np.array(a, float)
    a.flags.writeable = False
    return a


class Rig:
    """Runs the compiled step on a simulator with a reference given each step: position p, unit
    direction d with path speed v and acceleration a along it (xd_d = d v, xdd_d = d a),
    orientation R, force axes and forces, alpha; optionally a forward model's mode (in contact,
    learning while alpha is 0, its feed-forward cancelling friction along the motion)."""

    def __init__(self, sim, posture, impedance=Impedance(), transition=TRANSITION_IMPEDANCE, min_eig=1e-3,
                 fm: ForwardModel | None = None):
        self.sim, self.fm = sim, fm
        self.st, self.terms = np.zeros(1, kernels.STEP), np.zeros(1, kernels.TERMS)
        self.law = np.zeros(2, kernels.LAW)
        self.law[0], self.law[1] = law_record(impedance, posture), law_record(transition, posture)
        s = self.s = self.st[0]
        s["dt"], s["timeout"], s["max_sat"], s["max_speed2"] = sim.dt, math.inf, math.inf, math.inf
        s["min_eig"], s["max_inertia"], s["late_limit"] = min_eig, math.inf, math.inf
        s["window_t"] = s["press_t"] = s["t_end"] = s["contact_t"] = math.inf
        s["plan_dt"], s["ref"], s["free"], s["frame"] = 1.0, kernels.REF_PLAN, True, np.eye(3)
        s["saturated_at"], s["f_true"] = np.full(7, np.inf), sim.true_force()
        s["use_noise"] = sim.ft_noise_n > 0
        (fm or ForwardModel()).config.write(s)
        s["scale"] = 1.0
        self.model = WrenchModel() if fm is not None else None
        self.det = np.zeros(1, kernels.detect_dtype(detection.MEDIAN_N, detection.IMPACT_MEDIAN_N,
                                                     detection.TOUCH_LOOKBACK))
        self.rec = Recorder(1 << 16, {k: np.zeros(1 << 16) for k in Recorder.KNOWN}, sim.dt)

    def step(self, p, R, d=(1.0, 0.0, 0.0), v=0.0, a=0.0, force_axes=(False, False, False), force_n=(0, 0, 0),
             alpha=0.0, in_contact=False, mode="table"):
        """One step towards the reference; returns (the terms at the step's state, the torques)."""
        s, sim = self.s, self.sim
        s["R_d"], s["seg_dir"], s["force_axes"], s["force_n"] = R, d, np.asarray(force_axes, float), force_n
        s["seg_start"], s["a0"] = s["t"], alpha
        s["a1"], s["ramp"], s["in_contact"] = alpha, 0.0, in_contact
        if self.fm is not None:
            m = self.fm.model(mode)
            s["use_fm"], s["n_updates"], s["forgetting"] = True, m.n_updates, m.forgetting
            fm = (m.W, m.P)
        else:
            fm = (np.zeros((3, 7)), np.eye(7))
        noise, s["noise_i"] = sim.noise_block()
        rows, prev_v = self.rec.buffers()
        s["rec_k"], s["max_steps"] = self.rec.k, 1
        plan = (np.array([p], float), _ro([0.0]), _ro([v]), _ro([a]), _ro([0.0]))
        kernels.run_steps(sim.compiled(), self.st, self.law, self.terms, self.det, fm, plan, (rows, prev_v, noise))
        assert s["reason"] == kernels.R_MAX_STEPS and s["steps"] == 1, s["reason"]
        self.rec.k = int(s["rec_k"])
        sim.after_compiled(int(s["noise_i"]))
        if self.fm is not None:
            m.n_updates = int(s["n_updates"])
        T = {k: self.terms[0][k].copy() for k in ("p", "R", "xd", "Lambda")}
        return T, s["u"].copy()
