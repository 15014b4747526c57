"""Move the Panda down onto the table with the transition controller and print the impact force.

    python examples/press_table.py [--speed 0.05]
"""

from __future__ import annotations

import argparse

import numpy as np

from cc_viz.control.controller import TRANSITION_IMPEDANCE, Reference, TaskSpaceController
from cc_viz.model import robot, scene
from cc_viz.model.dynamics import ArmDynamics
from cc_viz.model.sim import Simulator


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--speed", type=float, default=0.05, help="approach speed [m/s]")
    args = ap.parse_args()
    sc, dyn = scene.load_scene("table.xml"), ArmDynamics()
    R = np.diag([1.0, -1.0, -1.0])
    q0, _ = dyn.solve_ik(np.array([0.45, 0.0, 0.1]), R)
    sim = Simulator(sc, q0, ft_noise_n=0.2)
    ctl = TaskSpaceController(impedance=TRANSITION_IMPEDANCE, posture=q0)
    target, contact_at, peak = sim.ee_position(), None, 0.0
    while sim.time < 5.0:
        f = sim.measured_force()
        if contact_at is None and f[2] > 2.0:
            contact_at, target = sim.time, sim.ee_position()
            print(f"contact at t = {sim.time:.3f} s, z = {target[2]:.4f} m")
        if contact_at is None:
            speed = args.speed * min(sim.time / 0.2, 1.0)
            target = target + np.array([0, 0, -speed * sim.dt])
            ref = Reference(position=target, rotation=R, velocity=np.r_[0, 0, -speed, 0, 0, 0])
        else:
            ref = Reference(position=target, rotation=R)
            peak = max(peak, f[2])
            if sim.time - contact_at > 0.1:
                break
        q, qd = sim.joint_state()
        sim.step(ctl.compute(dyn.update(q, qd), q, qd, ref, f, sim.dt))
    print(f"approach {args.speed:.3f} m/s -> impact force {peak:.1f} N" if contact_at else "no contact")


if __name__ == "__main__":
    main()
