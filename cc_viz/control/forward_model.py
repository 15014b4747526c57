"""Online forward model of the end-effector force per contact mode -> stiffness and feed-forward.

While no contact change is expected, the default controller predicts the external force on the
tool from the motion (paper Sec. 5, after Sidhik et al.'s variable impedance controller):

    f_hat = W phi,   phi = [|f_n| v_hat (3), v (3), 1]   (computed in the step: ``kernels.rls_step``)

with v the end-effector velocity [m/s], v_hat its direction and |f_n| the magnitude of the force
along the force-controlled axes [N] (Coulomb friction is |f_n| mu along -v_hat; the v terms
capture viscous drag). W (3 x 7) is fitted by recursive least squares with forgetting, one model
per contact mode (free space, on the table, on table and wall, ...).

* Its prediction error drives variable impedance: a large error (unexpected forces) stiffens the
  motion axes within bounds, a small one relaxes them again, smoothly (first-order filter).
* Its prediction of the friction against the reference's motion is the resistive force to cancel
  (h_ff, ``kernels._feed_forward``). Coulomb friction opposes the sliding and is at most mu |f_n|,
  so the prediction counts only along the motion, against it, up to ``friction_max`` |f_n|, and
  fades in with the reference speed: a model that extrapolates (a constant it fitted, a direction
  it never slid in, a bounce) cannot push a holding tool or one at a mode switch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

N_FEATURES = 7


class WrenchModel:
    """Recursive least squares from features to the external force (3,) in one contact mode.

    Args:
        forgetting: RLS forgetting factor per update (0 < forgetting <= 1).
        prior_variance: initial parameter covariance scale.
    """

    def __init__(self, forgetting: float = 0.999, prior_variance: float = 10.0):
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting}")
        self.forgetting = forgetting
        self.W = np.zeros((3, N_FEATURES))
        self.P = np.eye(N_FEATURES) * prior_variance
        self.n_updates = 0


@dataclass(frozen=True)
class AdaptationConfig:
    """How prediction error maps to stiffness.

    Attributes:
        error_low_n / error_high_n: filtered error [N] below which stiffness is nominal and above
            which it is at its maximum (linear in between).
        max_scale: the largest stiffness multiplier on the motion axes.
        time_constant_s: smoothing of the error and the scale [s].
        min_updates: updates before a mode's predictions are trusted for h_ff.
        friction_max: the largest friction coefficient a prediction may imply: its part off the
            force-controlled directions is at most this times their force.
        ff_speed_mps: h_ff fades in linearly with the reference speed up to this [m/s].
    """

    error_low_n: float = 1.0
    error_high_n: float = 5.0
    max_scale: float = 2.0
    time_constant_s: float = 0.2
    min_updates: int = 200
    friction_max: float = 1.2
    ff_speed_mps: float = 0.01

    def write(self, s) -> None:
        """Into the compiled step's record s (``kernels.STEP``)."""
        s["fm_tau"], s["err_low"], s["err_high"], s["max_scale"], s["min_updates"] = (
            self.time_constant_s, self.error_low_n, self.error_high_n, self.max_scale, self.min_updates)
        s["mu_max"], s["ff_speed"] = self.friction_max, self.ff_speed_mps


class _AdaptSlot:
    """A float attribute of a :class:`ForwardModel` held in one element of its ``adapt`` array
    (which the compiled step updates in place)."""

    def __init__(self, index: int):
        self.index = index

    def __get__(self, obj, owner=None):
        return self if obj is None else float(obj.adapt[self.index])

    def __set__(self, obj, value: float) -> None:
        obj.adapt[self.index] = value


class ForwardModel:
    """Per-contact-mode wrench models, the filtered prediction error and the stiffness scale."""

    def __init__(self, config: AdaptationConfig = AdaptationConfig()):
        self.config = config
        self.models: dict[str, WrenchModel] = {}
        # The filtered error [N] and the stiffness scale, which the compiled step updates.
        self.adapt = np.array([0.0, 1.0])

    filtered_error_n = _AdaptSlot(0)
    stiffness_scale = _AdaptSlot(1)

    def to_dict(self) -> dict:
        """Full state as plain lists (JSON; floats round-trip exactly)."""
        return {"filtered_error_n": self.filtered_error_n, "stiffness_scale": self.stiffness_scale,
                "models": {k: {"W": m.W.tolist(), "P": m.P.tolist(), "n_updates": m.n_updates,
                               "forgetting": m.forgetting} for k, m in self.models.items()}}

    @classmethod
    def from_dict(cls, data: dict, config: AdaptationConfig = AdaptationConfig()) -> "ForwardModel":
        """Inverse of :meth:`to_dict` (ValueError naming the key on bad data)."""
        fm = cls(config)
        try:
            fm.filtered_error_n = float(data["filtered_error_n"])
            fm.stiffness_scale = float(data["stiffness_scale"])
            for mode, d in data["models"].items():
                m = WrenchModel(forgetting=float(d["forgetting"]))
                m.W = np.array(d["W"], dtype=float).reshape(3, N_FEATURES)
                m.P = np.array(d["P"], dtype=float).reshape(N_FEATURES, N_FEATURES)
                m.n_updates = int(d["n_updates"])
                if not (np.all(np.isfinite(m.W)) and np.all(np.isfinite(m.P))):
                    raise ValueError(f"models.{mode}: non-finite numbers")
                fm.models[str(mode)] = m
        except (KeyError, TypeError, AttributeError) as exc:
            raise ValueError(f"forward model state: missing or malformed {exc}") from exc
        return fm

    def model(self, mode: str) -> WrenchModel:
        if mode not in self.models:
            self.models[mode] = WrenchModel()
        return self.models[mode]
