"""``kernels``: the compiled kernels module, imported on first use.

Importing numba costs ~0.5 s; the app opens its port before it steps any physics, so the modules
that call kernels (dynamics, controller, forward_model) import them through here, lazily.
"""

import importlib.util
import sys


def _lazy(name: str):
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.find_spec(name)
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


kernels = _lazy("cc_viz.kernels")
