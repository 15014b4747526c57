"""The generated-task families by name: ``generate(seed, family)``.

- ``axis`` (:mod:`cc_viz.task.generate`): three_contacts in new geometry, every face and
  approach along a world axis, contacts kept to the end.
- ``changing`` (:mod:`cc_viz.task.changing`): ramps, tilted and turning tools, lift-offs and
  re-touches, friction 0.1-1.0, stiff and soft surfaces.
"""

from __future__ import annotations

from cc_viz.task import changing, generate as axis
from cc_viz.task.generated import Generated

__all__ = ["FAMILIES", "generate"]

FAMILIES = {"axis": axis.generate, changing.NAME: changing.generate}


def generate(seed: int, family: str = "axis") -> Generated:
    """The generated task of this seed in this family (ValueError naming the families)."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {', '.join(FAMILIES)}, got {family!r}")
    return FAMILIES[family](seed)
