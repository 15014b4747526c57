"""What a worker process loads before its first run, so that its first run costs what the others do.

Importing this module is the warm-up (multiprocessing's preload names modules, not functions): the
framework's imports (~0.65 s: Pinocchio, scipy, MuJoCo, numba) and its compiled kernels (~0.2 s
from numba's disk cache; a trial's first step otherwise loads them). The local pool's fork server
imports it once (cc_viz.batch.runner), so that every worker forked from it starts warm; a spawned worker
paid ~1.1 s of its own first. Ray workers import it once each (cc_viz.batch.runner.start_ray).

Nothing a run reads is changed: the throwaway experiment draws no noise of any later run, and
warm_up touches no state a trial reads.
"""

from __future__ import annotations


def _warm() -> None:
    from cc_viz.learning import rundir  # noqa: F401 - a sweep's run writes its files with it
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import DEFAULT_TASK, load_task
    from cc_viz.trial.compiled_step import warm_up

    ex = Experiment(load_task(DEFAULT_TASK))
    warm_up(ex.sim)


try:
    _warm()
except Exception:  # noqa: BLE001 - the fork server ignores only an ImportError of its preload and
    pass  # would die of anything else, and the pool with it; a run that fails the same way says why
