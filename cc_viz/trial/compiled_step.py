"""Loading the compiled step: ``run_steps``' arguments with the types a trial passes, and
``warm_up``, which calls it once with them.

Apart from ``trial`` (which imports planning, beliefs and SciPy): the first start's compile
(``batch.warmup``) builds these arguments in two child processes, where every import is on the
critical path of the first start.
"""

from __future__ import annotations

import numpy as np

from cc_viz.control import detection
from cc_viz.control.fast import kernels
from cc_viz.model.sim import Simulator
from cc_viz.trial.records import Recorder

# Placeholders for what a compiled call does not read (typed as what it reads when it does).
NO_PLAN_P, NO_PLAN = np.zeros((1, 3)), np.zeros(1)
NO_PLAN.flags.writeable = False  # as the plan's samples are passed: one compiled signature
NO_SEARCH = np.zeros(1)
NO_SEARCH.flags.writeable = False
NO_FM = (np.zeros((3, 7)), np.eye(7))


def step_arguments(sim: Simulator) -> tuple:
    """``run_steps``' arguments with the types a trial passes, for a call that runs no step
    (max_steps 0) and touches no state a trial reads: what loads (or compiles) the step."""
    st = np.zeros(1, kernels.STEP)
    det = np.zeros(1, kernels.detect_dtype(detection.MEDIAN_N, detection.IMPACT_MEDIAN_N, detection.TOUCH_LOOKBACK))
    rows, prev_v = Recorder(2, {k: np.zeros(2) for k in Recorder.KNOWN}, sim.dt).buffers()
    return (sim.compiled(), st, np.zeros(2, kernels.LAW), np.zeros(1, kernels.TERMS), det, NO_FM,
            (NO_PLAN_P, NO_PLAN, NO_PLAN, NO_PLAN, NO_SEARCH), (rows, prev_v, np.zeros((0, 10))))


def warm_up(sim: Simulator) -> None:
    """Load the compiled step (the first time after an install or an edit of ``kernels``: compile
    it) with the argument types a trial passes, so that a trial does not stall at its first step."""
    kernels.run_steps(*step_arguments(sim))
    kernels.ramp_value(0.0, 0.0, 0.0, 0.0, 0.0)  # Activation.value's, called from Python
