"""A contact as a trial meets it between compiled steps: the detector's events, the touch reflex
starting, the contact accepted (hold where the tool stopped, the press along the new normal once
the impact window has ended) and the press applied. :class:`ContactEvents` is a part of
:class:`cc_viz.trial.trial.Trial` (a base class); the attributes it uses are the trial's."""

from __future__ import annotations

import math

import numpy as np

from cc_viz.control.fast import kernels
from cc_viz.planning import plan

#: The touch reflex blends into the low gains in this long [s] (``cc_viz.trial.trial``: when it starts).
REFLEX_S = 0.01


class ContactEvents:
    """Between steps: detection's events, the reflex, a new contact and its press (a base class of ``Trial``)."""

    def _detected(self, ev: int) -> None:
        """After a step whose detector found something: complete it; the contact it accepted, or a
        touch that starts the reflex."""
        if self.detector.events(ev & ~kernels.EV_REFLEX, self.t):
            self._on_contact()
        elif ev & kernels.EV_REFLEX:
            self._start_reflex()

    def _start_reflex(self) -> None:
        """A touch before the path slowed for it: blend into the low gains at once and go on at the
        approach velocity (the region's windows no longer apply) until detection decides."""
        s = self.s
        s["ref"], s["reflex_s"], s["reflex_armed"] = kernels.REF_REFLEX, s["s"], False
        s["v_approach"] = self.v_approach[self.seg_expects]
        self._reflex_touch_s = self.results[self.seg_expects].touch_time_s
        self._windows = []
        self._next_window()
        self.alpha.ramp(self.t, 1.0, REFLEX_S)

    def _surfaces_in_contact(self) -> list[str]:
        """The surfaces the task says the active contacts are on (the forward model's mode)."""
        on = {s.contact: s.surface for s in self.segments if s.contact}
        return [on[n] for n in self.active if on.get(n)]

    def _on_contact(self) -> None:
        """The detector accepted the expected contact: hold where the tool stopped (an early contact
        cuts the segment short) and, once the impact window has ended, press along the new normal."""
        if self.truth is not None:  # judging: the surface really hit
            self.detector.record_surface(self.truth, {self.results[n].surface for n in self.active})
        s = self.s
        res = self.results[self.seg_expects]
        res.reflex = bool(s["ref"] == kernels.REF_REFLEX and res.touch_time_s == self._reflex_touch_s)
        self.seg_contact_t = self.t
        s["contact_t"], s["free"], s["advance"] = self.t, False, kernels.ADVANCE_CONTACT
        self._cstate_key = None  # a new surface and force axis
        self.p_target = self.dyn.forward(self.sim.measured_joint_angles())[0]  # where the encoders say it stopped
        s["ref"] = kernels.REF_HOLD
        self._next_window()
        seg = self.segments[self.seg_index]
        n = plan.contact_normal(seg.normal, self.seg_dir)
        # Until its press the new normal is force controlled at 0 N (released), except where the
        # framework met it sliding on other contacts: detected only once it stopped the tool, it
        # carries its whole impact then, and released there the force fell in a step (seed 0: wall
        # 9.0 -> 3.5 N, obstacle 11.0 -> 2.0 N), the measured impact ended there and the wall needed
        # 0.10 m/s for 8 N, as jerky as reactive's worst; there it keeps the force it carries. (A
        # free-space touch, detected ~2 ms in, stays loaded by the tool's momentum: 8.5 -> 7.4 N.)
        # The baselines release it, then press; so does the reflex (its force is the stiff gains').
        keep = self.policy.holds_contact_force and bool(self.active) and not res.reflex
        self.active[self.seg_expects] = (n, self.detector.contact_force_n if keep else 0.0)
        res.normal = n.copy()
        nxt = self.segments[self.seg_index + 1].waypoint if self.seg_index + 1 < len(self.segments) else None
        ax = plan.world_axis(n)
        press = seg.press_n if seg.press_n is not None else self.settings.hold_force_n
        if nxt is not None and ax is not None and nxt.force_axes[ax]:  # the next segment's, as there
            press = float(-n[ax] * nxt.target_force_n[ax])
        # The press along the new normal starts when the impact window ends: pressed at once, its
        # rise would be measured as impact (a 5 N press lifted a 3 N impact at 0.03 m/s to 5.9 N:
        # no target under the press force could be learned).
        self._press = (self.seg_expects, float(press), self.detector.impact_window_end)
        s["press_t"], s["f_contact"] = self._press[2], 0.0
        self.policy.on_contact(self.alpha, self.t)

    def _apply_press(self) -> None:
        name, force, _ = self._press
        if name in self.active:
            self.active[name] = (self._measured_normal(name), force)
        self._press, self._cstate_key = None, None
        self.s["press_t"] = math.inf

    def _measured_normal(self, name: str) -> np.ndarray:
        """The new contact's normal for its press (the task file's, else its surface's face in the
        environment file, else the approach's axis: ``config.trial_segments``), after recording the
        measured force's direction from contact to the press (``measured_normal``). That direction
        is not used: it lies anywhere in the friction cone around the normal (a flat platform at mu
        0.3 read 10-16 deg off +z as the impacts grew; a press along +z on a 20 deg ramp reads +z)."""
        f = np.array(self.s["f_contact"])
        size = float(np.linalg.norm(f))
        if size > 0.0:
            self.results[name].measured_normal = f / size
        return self.active[name][0]
