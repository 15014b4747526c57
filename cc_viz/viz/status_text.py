"""The app's text panels: the results table and the status line, as Markdown from a snapshot."""

from __future__ import annotations

import math

from cc_viz.app.views import Snapshot
from cc_viz.batch.warmup import COMPILING


#: A non-breaking space: a header's words and unit stay on one line in the narrow panel.
NBSP = "\u00a0"
#: "Broken" of a contact kept to the end of the trial (and every cell of a contact not made).
NOT_BROKEN = "—"


def results_markdown(snap: Snapshot, last: int = 25, last_contacts: int = 5) -> str:
    """The results tables, one value per cell and headers of one line (the panel is ~300 px wide):
    one row per trial (the last ``last``), the impacts (one row per trial and contact of the last
    ``last_contacts`` trials, with notes below), then the contacts made and broken
    (:func:`contacts_markdown`)."""
    if not snap.rows:
        return "No trials yet." + _saved_text(snap)
    head = ["#", "status", "ctrl", f"time{NBSP}[s]", f"low{NBSP}gain{NBSP}[s]"]
    lines = ["**Trials**", "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in snap.rows[-last:]:
        lines.append(f"| {r.index} | {r.status.split(':')[0][:12]} | {r.controller} | {r.completion_time_s:.2f} | "
                     f"{r.transition_time_s:.2f} |")
    if len(snap.rows) > last:
        lines.append(f"\n(last {last} of {len(snap.rows)} trials; download trials.csv for all)")
    lines.append("\n" + impacts_markdown(snap.rows, last_contacts))
    lines.append("\n" + contacts_markdown(snap.rows, last_contacts))
    rejected = [f"{c.name} at {t:.2f} s: {why}" for c in snap.rows[-1].contacts for t, why in c.rejected_detections]
    if rejected:  # refused detections of the last trial, with why (issue 14: shown, not silently dropped)
        lines.append(f"\nTrial {snap.rows[-1].index}, detections refused: " + "; ".join(rejected[:6])
                     + (f" (+{len(rejected) - 6} more)" if len(rejected) > 6 else ""))
    return "\n".join(lines) + _saved_text(snap)


def impacts_markdown(rows, last: int = 5) -> str:
    """Each contact's impact in the last ``last`` trials: force F and its target F_d [N], the
    approach velocity v [m/s], the belief's std and the prediction error [mm]; one value per cell
    (NOT_BROKEN where a contact was not detected), notes (reflex, refused detections) below."""
    head = ["#", "contact", "F", "F_d", "v", "σ", "err"]
    lines = ["**Impacts** (F, F_d [N]; v [m/s]; σ, err [mm])" + (f", last {last} trials" if len(rows) > last else ""),
             "", "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    notes = []
    for r in rows[-last:]:
        for c in r.contacts:
            hit = c.detected
            f = f"{_nan(c.impact_force_n):.1f}" if hit else NOT_BROKEN
            err = f"{1e3 * _nan(c.prediction_error_m):.1f}" if hit else NOT_BROKEN
            lines.append(f"| {r.index} | {c.name} | {f} | {c.target_force_n:g} | {c.approach_velocity_mps:.3f} | "
                         f"{1e3 * max(c.belief_std_m):.1f} | {err} |")
            why = ([] if hit else ["not detected"]) + (["met early (reflex)"] if c.reflex else []) + (
                [f"{len(c.rejected_detections)} detections refused"] if c.rejected_detections else [])
            if why:
                notes.append(f"trial {r.index}, {c.name}: {', '.join(why)}")
    if notes:
        lines.append("\n" + "; ".join(notes))
    return "\n".join(lines)


def contacts_markdown(rows, last: int = 5) -> str:
    """When each contact of the last ``last`` trials was made (detected) and broken (released by
    a segment; NOT_BROKEN if kept to the end) [s into the trial], and the normal force control used
    after it: one row per trial and contact, one value per cell."""
    head = ["#", "contact", f"made{NBSP}[s]", f"broken{NBSP}[s]", "normal"]
    lines = ["**Contacts made and broken**" + (f" (last {last} trials)" if len(rows) > last else ""), "",
             "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows[-last:]:
        for c in r.contacts:
            made, broken, normal = c.detected_at_s if c.detected else None, c.released_at_s, c.normal
            lines.append(f"| {r.index} | {c.name} | {'not made' if made is None else f'{made:.2f}'} | "
                         f"{NOT_BROKEN if broken is None else f'{broken:.2f}'} | "
                         f"{NOT_BROKEN if normal is None else _vector(normal)} |")
    return "\n".join(lines)


def _nan(x: float | None) -> float:
    """A value not measured (None) as nan, which the table prints."""
    return float("nan") if x is None else x


def _vector(v) -> str:
    return "(" + ", ".join(f"{round(x, 2) + 0.0:.2f}" for x in v) + ")"  # + 0.0: no "-0.00"


def _saved_text(snap: Snapshot) -> str:
    return f"\n\nSaved after every trial in `{snap.save_dir}`" if snap.save_dir is not None else ""


def status_markdown(snap: Snapshot) -> str:
    speed = "max" if math.isinf(snap.speed) else f"{snap.speed:g}x"
    parts = [f"**{snap.task_label}** · {snap.controller} · {speed}"]
    if snap.trial is not None:
        t = snap.trial
        parts.append(f"trial **{t.index}** · t = {t.t:.2f} s · {t.phase} · α = {t.alpha:.2f}")
        if snap.run_total > 1:
            parts.append(f"run {snap.run_done + 1}/{snap.run_total}")
    else:
        parts.append(f"idle · {len(snap.rows)} trial{'s' * (len(snap.rows) != 1)} done")
    if snap.compiling:
        parts.append(f"**{COMPILING}**: trials start when it is ready")
    elif snap.preparing:
        parts.append("**preparing the controller**: loading its compiled kernels (the first start after an "
                     "install compiles them, ~20 s); trials start when it is ready")
    if snap.paused:
        parts.append("**paused**")
    if snap.pending:
        parts.append("after this trial: " + ", ".join(dict.fromkeys(snap.pending)))
    return "  \n".join(parts)
