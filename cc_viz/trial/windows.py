"""The plan's windows as a trial meets them between compiled steps: the ramps of alpha into and
out of the transition phase (Eq. 6), and the plan's end without its contact (the late-contact
search at the approach velocity, or a hold). :class:`PlanWindows` is a part of
:class:`cc_viz.trial.trial.Trial` (a base class); the attributes it uses are the trial's."""

from __future__ import annotations

import math

import numpy as np

from cc_viz.control.fast import kernels
from cc_viz.planning import smooth_step


def read_only(a: np.ndarray) -> np.ndarray:
    """A read-only view of a (a compiled call types read-only and writable arrays apart)."""
    v = a.view()
    v.flags.writeable = False
    return v


class PlanWindows:
    """Between steps: the plan's windows and its end (a base class of ``Trial``)."""

    def _update_alpha_from_plan(self) -> None:
        """Start the ramps of the plan's windows whose time has come (only the framework has any)."""
        tau = self.t - self.seg_start_t
        while self._windows and self._windows[0].t_start <= tau + 1e-12:
            w = self._windows.pop(0)
            if w.kind == "approach":
                if self.alpha.a1 >= 1.0:  # already in (or blending into) the transition phase
                    continue
                self.alpha.ramp(self.t, 1.0, w.t_end - w.t_start)
                self.region_entries.append((self._pending() or "", self.t + (w.t_end - w.t_start)))
                if self._pending():
                    self.results[self._pending()].entered_region = True
            elif w.kind == "release":
                self.alpha.ramp(self.t, 0.0, w.t_end - w.t_start)
        self._next_window()

    def _next_window(self) -> None:
        """When the compiled step must stop for the plan's next window (segment time [s])."""
        live = self._windows and self.seg_timing is not None and self.seg_contact_t is None
        self.s["window_t"] = self._windows[0].t_start if live else math.inf

    def _plan_ended(self) -> None:
        """The plan's end without its contact: the late-contact search goes on along the segment,
        the speed changing smoothly (Eq. 7) from the plan's last to the approach velocity over T,
        in the transition phase. A segment expecting nothing holds its end."""
        s, st, timing = self.s, self.settings, self.seg_timing
        if self.seg_expects is None:
            s["ref"], self.p_target = kernels.REF_HOLD, self.seg_start_p + self.seg_dir * timing.s_total
            return
        v_end, v2 = float(timing.v[-1]), self.v_approach[self.seg_expects]
        u = np.arange(int(math.ceil(st.transition_time_s / self.sim.dt)) + 1) * self.sim.dt / st.transition_time_s
        v = np.where(u < 1.0, smooth_step.velocity_profile(np.clip(u, 1e-12, 1.0 - 1e-12), v_end, v2), v2)
        v[0] = v_end
        self._search_v = read_only(v)
        s["ref"], s["ext_t0"], s["ext_v"], s["ext_s"], s["v_approach"] = (kernels.REF_SEARCH, self.seg_start_t
                                                                           + timing.t_end, v_end, 0.0, v2)
        if self.policy.on_late(self.alpha, self.t, st.transition_time_s):
            self.results[self.seg_expects].entered_region = True
