"""The three controllers a trial can run, as one small interface (paper Sec. 6's comparison).

* **framework**: plans the pending contact's region (``plan``), blends into the transition
  controller before p_c and back out after stable contact or on leaving the region (not on the
  segment that ends in the contact: there it is late, met at v2), uses the forward model and
  learns between trials; a touch before its blend is complete starts the touch reflex (``trial``).
  A released contact's force law blends into the motion law over T (Eq. 6's blend, per axis).
* **reactive**: no prediction, nominal speed, a hard switch to the low gains on detection and
  back after stable contact, and off the force law at a release (a real Panda's impedance
  controller with collision reflexes).
* **cautious**: the whole trajectory at the approach velocity in the transition phase.

``alpha`` is the trial's activation ramp (``controller.Activation``): set, ramp, and its target a1.
"""

from __future__ import annotations

from cc_viz.planning import plan, retiming


class Policy:
    """What differs between the controllers. The defaults are the framework's."""

    name = "framework"
    uses_forward_model = True  # the wrench model's feed-forward and stiffness revision (Sec. 5)
    learns = True              # beliefs and approach velocities are updated after the trial
    initial_alpha = 0.0        # controller activation at the start (1: the transition controller)
    approaches_past_end = True  # a contact believed past P's end is approached at v2 from P's end
    touch_reflex = True        # a touch met before slowing for it: low gains, approach velocity
    holds_contact_force = True  # a contact met sliding on others keeps its force from detection to the press
    fades_release = True       # a released contact's force law blends into the motion law over T

    def events_and_intervals(self, one, belief, v2: float, lam: float, axes, T: float, settle_s: float,
                             cap_at_path_speed: bool = False, turn=None, ends_in_contact: bool = False):
        """(retiming events, region intervals, whether alpha follows the plan's windows) of one
        segment's path planned for a pending contact with belief and approach velocity v2 (at
        most P's speed where the path enters the region, if ``cap_at_path_speed``), the tool
        turning on it as ``turn`` says (``plan.Turn``, None: it does not); ``ends_in_contact``:
        the segment ends in that contact (``plan.region_events``)."""
        intervals = plan.pending_intervals(one, belief, v2, lam, axes, settle_s, turn)
        return plan.region_events(one, intervals, v2, T, cap_at_path_speed, ends_in_contact), intervals, True

    def on_contact(self, alpha, t: float) -> None:
        """A contact was detected at t [s]."""

    def after_stable_contact(self, alpha, t: float, T: float) -> None:
        """Stable contact at t [s]: back to the default controller over T [s]."""
        alpha.ramp(t, 0.0, T)

    def on_late(self, alpha, t: float, T: float) -> bool:
        """The segment ended without its contact: go on in the transition phase; whether the
        region was (now) entered."""
        if alpha.a1 < 1.0:
            alpha.ramp(t, 1.0, T)
            return True
        return False


class Framework(Policy):
    pass


class Reactive(Policy):
    approaches_past_end = touch_reflex = holds_contact_force = False  # releases, then presses
    fades_release = False  # a hard switch off the force law at the release
    name = "reactive"
    uses_forward_model = learns = False

    def events_and_intervals(self, one, belief, v2, lam, axes, T, settle_s, cap_at_path_speed=False, turn=None,
                             ends_in_contact=False):
        return [], [], False  # no prediction: nominal speed throughout

    def on_contact(self, alpha, t):
        alpha.set(1.0, t)  # hard switch to the low gains on detection

    def after_stable_contact(self, alpha, t, T):
        alpha.set(0.0, t)

    def on_late(self, alpha, t, T):
        return False


class Cautious(Policy):
    approaches_past_end = touch_reflex = False  # (at the approach velocity throughout anyway)
    holds_contact_force = fades_release = False
    name = "cautious"
    uses_forward_model = learns = False
    initial_alpha = 1.0  # the transition controller throughout

    def events_and_intervals(self, one, belief, v2, lam, axes, T, settle_s, cap_at_path_speed=False, turn=None,
                             ends_in_contact=False):
        # The approach velocity from the first sample on; alpha stays at 1 (no windows).
        return [retiming.Approach(s_c=float(one.s[1]), v2=v2, T=T)], [], False

    def after_stable_contact(self, alpha, t, T):
        pass

    def on_late(self, alpha, t, T):
        return False


POLICIES = {p.name: p for p in (Framework(), Reactive(), Cautious())}
CONTROLLERS = tuple(POLICIES)  # "framework", "reactive", "cautious"


def policy(name: str) -> Policy:
    """The controller called ``name`` (ValueError naming the choices otherwise)."""
    if name not in POLICIES:
        raise ValueError(f"controller must be one of {CONTROLLERS}, got {name!r}")
    return POLICIES[name]
