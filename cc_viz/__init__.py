"""cc-viz: the changing-contact manipulation framework on a simulated Franka Panda."""

__version__ = "0.1.0"
