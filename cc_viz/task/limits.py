"""The bounds a task is checked against (``task.validation``, ``task.tables``): physically
sensible, so nothing downstream overflows (a std of 1e200 squares to inf) and a typo's magnitude
is refused with the field's name."""

from __future__ import annotations

#: Box that contact guesses must lie in, world frame [m]: ((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)).
WORKSPACE_BOX_M = ((-0.2, 1.0), (-0.8, 0.8), (-0.1, 1.0))
MAX_TRANSITION_S = 10.0  # T: the velocity change and blend; longer windows make no sense and cost memory
MAX_TIMEOUT_S = 600.0  # simulated seconds per trial: bounds the trajectory and every trial's memory
#: A quaternion is accepted (and normalised) when its norm is within this of 1.
QUAT_NORM_TOL = 0.01
#: Upper bounds of a task's numbers.
MAX_COORD_M = 2.0          # any coordinate of a start or segment point [m] (the Panda reaches 0.86 m)
MAX_STD_M = 1.0            # any standard deviation of a position [m] (guess, measurement, process)
MAX_STIFFNESS = 1e5        # controller stiffness [N/m or Nm/rad]
MAX_DAMPING_RATIO = 10.0
MAX_SPEED_MPS = 2.0        # v_min/v_max [m/s] (a Panda's end effector: 1.7 m/s at most)
MAX_BETA = 1.0             # learning rate [m/s per N]
MAX_FT_NOISE_N = 10.0      # F/T sensor noise std [N]
MAX_ENCODER_NOISE_RAD = 0.01
MAX_DEBOUNCE_S = 1.0
MAX_STABLE_CONTACT_S = 10.0
MAX_SEED = 2**63 - 1
MAX_AFTER_TRIAL = 1_000_000
#: Task and contact names: a safe character set (they label files, pages and run directories).
NAME_CHARS = "characters: letters, digits, ' ', '_', '.' or '-' (not starting with '.')"
MAX_NAME_LEN = 64
#: Hard ceiling of any impact force [N]: no target and no contact's max_impact_force_n above it
#: (a Panda's collision reflex trips at a few tens of N; more than this is a crash, not a contact).
MAX_IMPACT_CEILING_N = 50.0


def default_max_impact_n(target_force_n: float) -> float:
    """A contact's default maximum impact force [N]: twice its target, at least 5 N above it,
    never above the ceiling."""
    return min(MAX_IMPACT_CEILING_N, max(2.0 * target_force_n, target_force_n + 5.0))

#: A scheduled move longer than this is surely a typo [m].
MAX_MOVE_M = 0.5
