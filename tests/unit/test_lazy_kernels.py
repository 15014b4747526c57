"""cc_viz.control.fast.kernels: numba is imported only when a kernel is first asked for, and two threads
asking at once both get the real module (the app's simulation thread loads the kernels while
another thread may run a headless experiment)."""

import pathlib
import subprocess
import sys

_CHECK = """
import sys, threading
import cc_viz.model.dynamics, cc_viz.control.controller, cc_viz.control.forward_model, cc_viz.app.session
print("numba before", "numba" in sys.modules)
from cc_viz.control.fast import kernels
got, errors = [], []
start = threading.Barrier(4)
def ask():
    start.wait()
    try:
        got.append(kernels.STEP.itemsize + kernels.detect_dtype(7, 21, 150).itemsize + kernels.R_EVENTS)
    except Exception as e:
        errors.append(repr(e))
threads = [threading.Thread(target=ask) for _ in range(4)]
[t.start() for t in threads]
[t.join() for t in threads]
print("numba after", "numba" in sys.modules, "errors", errors, "agree", len(set(got)) == 1 and len(got) == 4)
"""


def test_kernels_import_on_first_use_and_concurrently():
    out = subprocess.run([sys.executable, "-c", _CHECK], capture_output=True, text=True, timeout=300,
                         cwd=pathlib.Path(__file__).resolve().parents[2])
    assert out.returncode == 0, out.stderr
    assert out.stdout.split("\n")[:2] == ["numba before False", "numba after True errors [] agree True"]
