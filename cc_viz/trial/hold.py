"""A trial's final hold, part of its outcome: at the end of a last segment that holds (it ends in
no contact of its own) the tool must still be at each active contact (made, not released) and
press along the contact's normal with the force its target asks for there.

Per contact: the force pressed along its normal n (from the surface towards the tool, so the
press is -F . n of the force F the tool exerts) averaged over the hold's last WINDOW_S, against
the target -F_d . n (F_d the last segment's force target with the contacts' presses,
``plan.force_frame``); and how far the tool ended from where the contact was made, along n (+: off
the surface, -: into it). A hold outside FORCE_TOL_N or POSITION_TOL_M on any contact makes the
trial's status ``"ok, hold short: obstacle 0.2 N of 5 N, 7.7 cm off"`` (all its contacts were
met, the hold was not); a trial that ends in the hold (a press on a contact that is not there
pushed the tool to the edge of the arm's workspace) is judged where it ended and says so after
its "aborted: ...". The hold is judged from the simulator's record (the true tool position, the
noise-free wrist force), so no learning reads it (``Experiment.learn``). The force is the wrist
sensor's along each normal: where normals are not orthogonal, or the tool slides, other presses
and friction add to it (a tool pushed on past a contact that moved away reads the friction of
its slide), so the distance along the normal says the rest.

The tolerances come from measured runs, all three controllers, 6 trials each: the built-in
tasks and generated tasks 0-20 of both families, 1278 holds of 5 N. All but one task's ended
within 0.91 N of the target (the framework's, which blends back to the default law during the
hold; reactive's within 0.46 N, cautious' 0.19 N) and 3.6 mm of where the contact was made (the
soft contact's give under the press; rubber's the most). The one: changing_0's ramp, whose
framework hold had not settled by the end of its 0.5 s (trials 3-6: 7.1-8.1 N of 5 N), reported
short; the family's holds are 1 s since (``changing.HOLD_S``), and it holds. Approach's hold at
2 N ended 1.3 N over, at 25 N 4.2 mm in.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

WINDOW_S = 0.1        # the force is averaged over the hold's last 0.1 s [s]
FORCE_TOL_N = 2.0     # |pressed - target| along a contact's normal [N]
POSITION_TOL_M = 0.01  # |distance from where the contact was made| along its normal [m]
SHORT = "hold short"  # what a status says when the hold was not reached


class Held(NamedTuple):
    """One active contact at the end of the hold."""

    name: str
    force_n: float    # pressed along the normal, averaged over WINDOW_S [N]
    target_n: float   # what the target asks along the normal [N]
    error_m: float    # the tool's distance from where the contact was made, along the normal [m]

    @property
    def ok(self) -> bool:
        return abs(self.force_n - self.target_n) <= FORCE_TOL_N and abs(self.error_m) <= POSITION_TOL_M


def judge(contacts: dict[str, tuple[np.ndarray, np.ndarray]], target_force_n: np.ndarray, force_n: np.ndarray,
          p_m: np.ndarray) -> list[Held]:
    """The hold of each contact: name -> (unit normal (3,), where it was made (3,) [m]);
    target_force_n (3,): the force the tool is to exert [N]; force_n (k, 3): the force it exerted
    over the window [N]; p_m (3,): where the tool ended [m] (world frame)."""
    f = np.mean(force_n, axis=0)
    return [Held(name, float(-f @ n), float(-target_force_n @ n), float((p_m - made) @ n))
            for name, (n, made) in contacts.items()]


def short(held: list[Held]) -> str | None:
    """What was not held ("hold short: obstacle 0.2 N of 5 N, 7.7 cm off; ..."), None if all was."""
    out = [f"{h.name} {h.force_n:.1f} N of {h.target_n:g} N"
           + (f", {abs(h.error_m) * 100:.1f} cm off" if abs(h.error_m) > POSITION_TOL_M else "")
           for h in held if not h.ok]
    return f"{SHORT}: " + "; ".join(out) if out else None
