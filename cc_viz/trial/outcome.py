"""How a trial that stops early says why: a contact missed past its segment's end, a fault of the
simulation (non-finite or exploding joint state, torques saturated), and what the final hold did
not reach (``hold``). :class:`Outcome` is a part of :class:`cc_viz.trial.trial.Trial` (a base
class); the attributes it uses are the trial's."""

from __future__ import annotations

import math

import numpy as np

from cc_viz.planning import plan
from cc_viz.trial import hold
from cc_viz.trial.records import ContactResult

# Faults that abort a trial: joint speeds (norm of all seven) far beyond the Panda's limits (all
# seven at their limits make 6.3 rad/s), or every step at a torque limit for this long (the
# controller has lost the arm).
MAX_JOINT_SPEED_RADPS = 10.0
MAX_SATURATION_S = 0.05


class Outcome:
    """A trial's early end, in words (a base class of ``Trial``)."""

    def _hold(self) -> str | None:
        """What the final hold did not reach (``hold.short``; None: it held, or the trial is not in
        it): at the end of the last segment, or where the trial ended in it. A last segment ending
        in a contact of its own, or with none active, holds nothing. Each active contact's hold is
        written into its result."""
        last = self.segments[-1]
        if self.seg_index < len(self.segments) - 1 or last.contact is not None or not self.active:
            return None
        target = plan.force_frame(last.waypoint, list(self.active.values())).force_n
        k, w = self.rec.k, max(1, round(hold.WINDOW_S / self.sim.dt))
        made = {name: (n, _judged_or_measured(self.results[name])) for name, (n, _) in self.active.items()}
        held = hold.judge(made, target, self.rec.data["force"][max(k - w, 0):k], self.rec.data["p"][k - 1])
        for h in held:
            r = self.results[h.name]
            r.hold_force_n, r.hold_target_n, r.hold_error_m = h.force_n, h.target_n, h.error_m
        return hold.short(held)

    def _missed(self, within_m: float, why: str = "") -> str:
        """The status of a trial whose pending contact was not found within_m [m] past its end."""
        return (f"missed: contact {self.seg_expects!r} not found within {within_m:.2f} m past its segment's end{why}"
                + self._arm_blocked())

    def _arm_blocked(self) -> str:
        """Why a trial stopped, when the arm itself (not the tool) touches the world: "; the arm
        touches the environment: panda_link7 on 'wall'" (from the simulator's truth, for the user
        only: a tall wall met sideways with the tool upright stops the wrist with the tip 3.7 cm
        short, and the wrist's sensor feels nothing); "" without a truth or such a contact."""
        touching = [] if self.truth is None else self.truth.arm_contacts()
        if not touching:
            return ""
        return "; the arm touches the environment: " + ", ".join(f"{body} on {geom!r}" for body, geom in touching)

    def _fault(self, bad: int, speed2: float) -> str:
        """Why the simulation cannot go on (``kernels.joint_fault``'s code and |qd|^2)."""
        if bad == 1:  # a NaN or inf anywhere
            return "simulation diverged (non-finite joint state)"
        if bad == 2:
            return (f"simulation diverged (joint speed {math.sqrt(speed2):.1f} rad/s > "
                    f"{MAX_JOINT_SPEED_RADPS:g})")
        return f"torques saturated for {MAX_SATURATION_S * 1000:.0f} ms"


def _judged_or_measured(r: ContactResult) -> np.ndarray:
    """Where a contact was made: the true position when the truth was read, else the measured one."""
    return r.true_position_m if r.true_position_m is not None else r.measured_position_m
