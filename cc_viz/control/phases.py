"""The phases of a trial, one home: the ints recorded in the ``phase`` time series, their names,
and the one palette the viewer's trace and the figures colour them with."""

from __future__ import annotations

#: Phase ints, as recorded per control step in ``TrialRecord.series["phase"]``.
DEFAULT, BLENDING, TRANSITION, CONTACT = 0, 1, 2, 3
#: Names, indexed by the phase int.
PHASE_NAMES = ("default", "blending", "transition", "contact")
#: Colours [RGB 0-255], indexed by the phase int.
PHASE_RGB = (
    (40, 110, 220),   # default controller: blue
    (240, 160, 20),   # blending between default and transition controller: amber
    (150, 60, 200),   # transition (low-gain) phase, approaching contact: purple
    (220, 40, 40),    # in contact: red
)
