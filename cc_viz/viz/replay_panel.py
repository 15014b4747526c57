"""The app's "Record and replay" folder: scrub the last finished trial, download it as a replay.

While no trial runs, moving "Replay time" poses the robot from the last trial's recorded joint
angles (forward kinematics on the task's model, never the simulator's data) and draws the tool's
trace up to that time; "Back to live" (or a trial starting) returns to the live robot. Replay is
shared by every page, like the scene. "Download last trial (.html)" / "(.viser)" record that trial
(:mod:`cc_viz.viz.record`) and send the file to the page that clicked. A refusal (no trial yet,
one recording at a time) or a failure is one notification to that page; nothing else changes.

The beliefs a trial planned with are taken from the snapshots while it runs (afterwards the
session shows the learned ones), so the recording draws the regions the trial used.
"""

from __future__ import annotations

import logging
import threading
import types

import numpy as np
import viser

from cc_viz import replay
from cc_viz.session import Snapshot
from cc_viz.viz import gui as gui_mod


def app_colors(n: int):
    from cc_viz.viz.app import contact_colors  # the app imports this module

    return contact_colors(n)

log = logging.getLogger(__name__)

#: A detected contact's true point is shown from the first step whose tool position is this close.
_AT_CONTACT_M = 1e-3
_TRACE_STRIDE = 10


class ReplayPanel:
    """The folder's controls and the replay state; :meth:`frame` is called by the app's view thread.

    Attributes:
        time_s: the time of the last trial being shown [s], or None (live).
        slider, back, download_html, download_viser, info: the controls.
    """

    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("Record and replay"):
            self.info = gui.add_markdown("No finished trial yet.")
            self.slider = gui.add_slider("Replay time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0,
                                         disabled=True, hint="Scrub the last finished trial (while no trial runs)")
            self.back = gui.add_button("Back to live", icon=viser.Icon.PLAYER_PLAY, visible=False)
            self.download_html = gui.add_button("Download last trial (.html)", icon=viser.Icon.DOWNLOAD,
                                                hint="A standalone page that plays the trial with its charts")
            self.download_viser = gui.add_button("Download last trial (.viser)", icon=viser.Icon.DOWNLOAD,
                                                 hint="viser's recording file of the trial's scene")
        self.time_s: float | None = None
        self._planned: dict[int, tuple] = {}    # trial index -> (task, beliefs, approach velocity, lam)
        self._running: int | None = None        # the trial running in the last frame
        self._last = None                       # the TrialView shown in the folder
        self._kin: replay.Kinematics | None = None
        self._drawn = None
        self._restore = False
        self._recording = threading.Lock()
        self._wire()

    # ------------------------------------------------------------------ callbacks
    def _wire(self) -> None:
        @self.slider.on_update
        async def _(event) -> None:
            if event.client is None:  # the server's own update of the range
                return
            snap = self.app.session.snapshot()
            if snap.trial is not None:
                gui_mod.notify(event.client, "Replay waits", "a trial is running; scrub its replay when it ends",
                               "warning")
                return
            if snap.last_trial is None:
                gui_mod.notify(event.client, "Nothing to replay", "no trial has finished yet", "warning")
                return
            self.time_s = float(self.slider.value)
            self.back.visible = True

        @self.back.on_click
        async def _(event) -> None:
            self.leave()

        for button, kind in ((self.download_html, "html"), (self.download_viser, "viser")):
            @button.on_click
            def _(event, kind=kind) -> None:  # plain def: recording takes a second, off the event loop
                if event.client is not None:
                    self.download(event.client, kind)

    def leave(self) -> None:
        """Back to the live robot (the last trial's whole trace stays drawn, as after a trial)."""
        if self.time_s is not None:
            self.time_s = None
            self._restore = True
        self._drawn = None
        self.back.visible = False

    def download(self, client, kind: str) -> bool:
        """Record the last trial and send it as ``<task>-trial-NNN.<kind>`` to ``client``; a refusal
        or failure is one notification there. Returns whether a file was sent."""
        tape = self.tape(self.app.session.snapshot())
        if tape is None:
            gui_mod.notify(client, "Nothing to record", "no trial has finished yet", "warning")
            return False
        if not self._recording.acquire(blocking=False):
            gui_mod.notify(client, "Recording refused", "another recording is being made; try again in a moment",
                           "warning")
            return False
        try:
            from cc_viz.viz import record

            rec = record.record(tape, self.app.session.snapshot().scene, low_poly=self.app.low_poly)
            content = rec.html.encode() if kind == "html" else rec.viser
            client.send_file_download(f"{rec.stem}.{kind}", content, save_immediately=True)
        except Exception as e:  # noqa: BLE001 - a failed recording must not take the app down
            log.exception("recording trial %s failed", tape.index)
            gui_mod.notify(client, "Recording failed", f"trial {tape.index}: {type(e).__name__}: {e}", "error")
            return False
        finally:
            self._recording.release()
        return True

    # ------------------------------------------------------------------ the last trial as a tape
    def tape(self, snap: Snapshot) -> replay.Tape | None:
        """The last finished trial of ``snap`` as a tape (None: none yet)."""
        last = snap.last_trial
        if last is None:
            return None
        task, beliefs, velocity, lam = self._planned.get(last.index, (None,) * 4)
        if task is None or task.contact_names != snap.task.contact_names:   # unseen: the learned ones
            task, beliefs, velocity, lam = snap.task, snap.beliefs, snap.approach_velocity, snap.lam
        row = next((r for r in snap.rows if r.index == last.index), None)
        s = last.series
        detected = {}
        for name, p in last.detected.items():
            near = np.flatnonzero(np.linalg.norm(s["p"] - p, axis=1) < _AT_CONTACT_M)
            detected[name] = (float(s["t"][near[0]]) if len(near) else float(s["t"][-1]), np.asarray(p, float))
        return replay.Tape(task=task, index=last.index, status=row.status if row else "finished", series=s,
                           beliefs=dict(beliefs), lam=lam, approach_velocity=dict(velocity), detected=detected,
                           target_forces=dict(last.target_forces))

    # ------------------------------------------------------------------ drawing (view thread)
    def frame(self, snap: Snapshot) -> bool:
        """Keep the folder in step with the session; draw the replay. True: the robot shows the
        replay (the app must not pose it from the snapshot)."""
        running = snap.trial.index if snap.trial is not None else None
        if running is not None and running != self._running:  # a trial starts (numbers restart after a reset)
            self._planned = {**{i: v for i, v in self._planned.items() if i == running - 1},
                             running: (snap.task, dict(snap.beliefs), dict(snap.approach_velocity), snap.lam)}
        self._running = running
        last = snap.last_trial
        if last is not self._last:
            self._show_last(last)
            self._last = last
        if self._restore:
            self.app._shown.pop("params", None)   # the app redraws the live beliefs and regions
            if last is not None and snap.trial is None:
                self._draw(last, float("inf"), snap)
        self._restore = False
        if self.time_s is None:
            return False
        if snap.trial is not None or last is None:  # a trial started (or the task changed): live wins
            self.leave()
            self._restore = False
            return False
        self._draw(last, self.time_s, snap)
        return True

    def _show_last(self, last) -> None:
        if last is None:
            self.info.content = "No finished trial yet."
            self.slider.disabled = True
            self.leave()
            return
        if not len(last.series["t"]):  # e.g. a trial that failed in its first step: nothing to scrub
            self.info.content = f"Last trial: **{last.index}** recorded no steps."
            self.slider.disabled = True
            self.leave()
            return
        self.info.content = (f"Last trial: **{last.index}**, {last.t:.2f} s. Scrub it below while no trial runs; "
                             "download it as a page that plays it anywhere.")
        self.slider.max = max(round(float(last.series["t"][-1]), 2), 0.01)
        self.slider.disabled = False

    def _draw(self, last, time_s: float, snap: Snapshot) -> None:
        s = last.series
        if "q" not in s or not len(s["t"]):
            return
        k = replay.step_at(s["t"], time_s)
        key = (id(last), k)
        if key == self._drawn:
            return
        if self._drawn is None and np.isfinite(time_s):
            self._draw_planned(last, snap)
        if self._kin is None or self._kin.scene.model is not snap.scene.model:
            self._kin = replay.Kinematics(snap.scene)
        pose = self._kin.pose(s["q"][k])
        app = self.app
        app.view.update(types.SimpleNamespace(xpos=pose.xpos, xquat=pose.xquat))
        trace = app.trace
        trace.clear()
        for i in list(range(0, k + 1, _TRACE_STRIDE)) + ([k] if k % _TRACE_STRIDE else []):
            trace.append(s["p"][i], int(s["phase"][i]))
        trace.flush()
        self._drawn = key if np.isfinite(time_s) else None

    def _draw_planned(self, last, snap: Snapshot) -> None:
        """The beliefs, regions on P and p_c the replayed trial planned with (when they were seen)."""
        if last.index not in self._planned:
            return
        task, beliefs, velocity, lam = self._planned[last.index]
        app = self.app
        names = [n for n in task.contact_names if n in beliefs and n in app.beliefs]
        if names != list(snap.task.contact_names):   # another task's contacts: leave the live drawing
            return
        for n in names:
            app.beliefs[n].set_from_covariance(beliefs[n].mean, beliefs[n].cov, lam)
        masks, p_c = app._path_model.regions(beliefs, lam, names, velocity)
        app.path.set_path(app._path_model.points, masks, app_colors(len(names)), p_c)
