"""``kernels``: the compiled kernels module, imported on first use.

Importing numba costs ~0.5 s; the app opens its port before it steps any physics, so the modules
that call kernels (dynamics, controller, forward_model) import them through here, lazily.
"""

import importlib


class _LazyModule:
    """A module imported at the first name asked of it, whose names it then holds itself (so
    later lookups are plain attribute reads, no call). Thread-safe, unlike
    ``importlib.util.LazyLoader`` on Python < 3.12 (a second thread could see the module half
    executed: "no attribute ..."): ``import_module`` makes a second importer wait for the first."""

    def __init__(self, name: str) -> None:
        self.__dict__["_name"] = name

    def __getattr__(self, attr: str):  # only for names not in __dict__ yet: before the import
        module = importlib.import_module(self.__dict__["_name"])
        self.__dict__.update(vars(module))
        return getattr(module, attr)


kernels = _LazyModule("cc_viz.control.kernels")
