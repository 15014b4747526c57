"""Controller step cost (dynamics terms + control law) beside one bare mj_step, in one run.

    python benchmarks/bench_controller.py [--steps 3000]

The arm presses on the table under force control while sliding, so mj_step has contacts.
"""

from __future__ import annotations

import argparse
import time

import mujoco
import numpy as np

from cc_viz import robot, scene
from cc_viz.controller import Reference, TaskSpaceController
from cc_viz.dynamics import ArmDynamics
from cc_viz.sim import Simulator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--steps", type=int, default=3000)
    args = ap.parse_args()
    sc = scene.load_scene("table.xml")
    dyn = ArmDynamics()
    R = np.diag([1.0, -1.0, -1.0])
    q0, _ = dyn.solve_ik(np.array([0.45, -0.1, robot.TIP_RADIUS_M - 0.003]), R)
    sim = Simulator(sc, q0)
    ctl = TaskSpaceController(posture=q0)
    p0 = sim.ee_position()
    axes = np.array([False, False, True])
    ctrl_us, step_us = [], []
    for k in range(args.steps):
        p = p0 + np.array([0.0, 0.05 * np.sin(k * 1e-3), 0.0])
        ref = Reference(position=p, rotation=R, force_axes=axes, force_n=np.array([0, 0, -10.0]))
        t0 = time.perf_counter()
        q, qd = sim.joint_state()
        terms = dyn.update(q, qd)
        u = ctl.compute(terms, q, qd, ref, sim.measured_force(), sim.dt)
        t1 = time.perf_counter()
        sim.data.ctrl[:] = u
        mujoco.mj_step(sim.model, sim.data)
        t2 = time.perf_counter()
        ctrl_us.append((t1 - t0) * 1e6)
        step_us.append((t2 - t1) * 1e6)
    ncon = sim.data.ncon
    c, s = np.array(ctrl_us[100:]), np.array(step_us[100:])
    print(f"{'':24s}{'median us':>12s}{'p99 us':>10s}")
    print(f"{'controller step':24s}{np.median(c):12.1f}{np.percentile(c, 99):10.1f}")
    print(f"{'bare mj_step':24s}{np.median(s):12.1f}{np.percentile(s, 99):10.1f}")
    print(f"controller / mj_step (median): {np.median(c) / np.median(s):.1f}x  (contacts at end: {ncon})")


if __name__ == "__main__":
    main()
