"""The app's "Record and replay" folder: scrub any finished trial, download it as a replay.

"Trial" chooses one of the finished trials held in memory (:class:`cc_viz.batch.replay.Shelf`: the
first and the latest in full, older ones at every 20th step, as the experiment keeps them); each
trial that finishes is chosen, and another task empties the list. While no trial runs, choosing a
trial or moving "Replay time" poses the robot from that trial's recorded joint angles (forward
kinematics on the scene it ran on, never the simulator's data), draws its trace up to that time and
the beliefs and regions it planned with; "Back to live" (or a trial starting) returns to the live
robot. Replay is shared by every page, like the scene. "Download trial (.html)" / "(.viser)"
record the chosen trial (:mod:`cc_viz.viz.record`; once per trial, the newest ahead while idle:
:mod:`cc_viz.viz.recordings`) and send the file to the page that clicked. A
refusal (no trial yet, a trial no longer held, one recording at a time) or a failure is one
notification to that page; nothing else changes.

The beliefs a trial planned with, and its scene (a later move changes the environment), are taken
from the snapshots while it runs (afterwards the session shows the learned ones) and kept with it.
"""

from __future__ import annotations

import logging
import threading
import time
import types

import numpy as np
import viser

from cc_viz.app.views import Snapshot
from cc_viz.batch import replay
from cc_viz.viz.notify import notify
from cc_viz.viz.path_model import contact_colors
from cc_viz.viz.recordings import Recordings
from cc_viz.viz.video_panel import VideoPanel

log = logging.getLogger(__name__)

_NONE = "no finished trial yet"


def trial_label(f: replay.Finished) -> str:
    """The chooser's text for a trial: ``"3: ok, 2.41 s"`` (a long status cut at its colon)."""
    return f"{f.index}: {f.status.split(':')[0]}, {f.duration_s:.2f} s"


class ReplayPanel:
    """The folder's controls and the replay state; :meth:`frame` is called by the app's view thread.

    Attributes:
        time_s: the time of the chosen trial being shown [s], or None (live).
        chosen: the number of the chosen trial (None: none held).
        chooser, slider, back, download_html, download_viser, info: the controls; folder: theirs.
        video: the mp4 button (:class:`cc_viz.viz.video_panel.VideoPanel`).
    """

    def __init__(self, app) -> None:
        self.app = app
        gui = app.server.gui
        with gui.add_folder("Record and replay") as self.folder:   # (the video button joins it)
            self.info = gui.add_markdown("No finished trial yet.")
            self.chooser = gui.add_dropdown("Trial", (_NONE,), initial_value=_NONE, disabled=True,
                                            hint="Which finished trial to scrub and download (the newest when one ends)")
            self.slider = gui.add_slider("Replay time [s]", min=0.0, max=1.0, step=0.01, initial_value=0.0,
                                         disabled=True, hint="Scrub the chosen trial (while no trial runs)")
            self.back = gui.add_button("Back to live", icon=viser.Icon.PLAYER_PLAY, visible=False)
            self.download_html = gui.add_button("Download trial (.html)", icon=viser.Icon.DOWNLOAD,
                                                hint="A standalone page that plays the chosen trial with its charts")
            self.download_viser = gui.add_button("Download trial (.viser)", icon=viser.Icon.DOWNLOAD,
                                                 hint="viser's recording file of the chosen trial's scene")
        self.time_s: float | None = None
        self.chosen: int | None = None
        self._shelf = replay.Shelf()
        self._labels: dict[str, int] = {}       # chooser text -> trial number, of the trials held
        self._planned: dict[int, tuple] = {}    # trial -> (task, beliefs, approach velocity, lam, scene)
        self._running: int | None = None        # the trial running in the last frame
        self._task_gen: int | None = None
        self._last = None                       # the session's last TrialView, once shelved
        self._kin: replay.Kinematics | None = None
        self._drawn = None
        self._restore = False
        self._recording = threading.Lock()
        self.recordings = Recordings()          # made once per trial, the newest ahead when idle
        self._idle_since: float | None = None
        self._wire()
        self.video = VideoPanel(app, self)      # "Download trial (.mp4)", at the folder's end

    # ------------------------------------------------------------------ callbacks
    def _wire(self) -> None:
        @self.slider.on_update
        async def _(event) -> None:
            if event.client is None:  # the server's own update of the range
                return
            if self._may_replay(event.client):
                self.time_s = float(self.slider.value)
                self.back.visible = True

        @self.chooser.on_update
        async def _(event) -> None:
            if event.client is not None:
                self._on_choose(event.client, self.chooser.value)

        @self.back.on_click
        async def _(event) -> None:
            self.leave()

        for button, kind in ((self.download_html, "html"), (self.download_viser, "viser")):
            @button.on_click
            def _(event, kind=kind) -> None:  # plain def: recording takes a second, off the event loop
                if event.client is not None:
                    self.download(event.client, kind)

    def _may_replay(self, client) -> bool:
        """Whether the chosen trial can be shown now; if not, one notification to ``client``."""
        if self.app.session.snapshot().trial is not None:
            notify(client, "Replay waits", "a trial is running; scrub a replay when it ends", "warning")
            return False
        if self.chosen_trial() is None:
            notify(client, "Nothing to replay", "no trial has finished yet", "warning")
            return False
        return True

    def _on_choose(self, client, label: str) -> None:
        if label == _NONE:   # the placeholder: nothing to choose
            return
        index = self._labels.get(label)
        if index is None or self._shelf.get(index) is None:
            now = trial_label(self.chosen_trial()) if self.chosen_trial() is not None else "none"
            notify(client, "Trial not held", f"{label!r} is no longer in memory (another task was "
                           f"loaded, or it is too old); the chosen trial stays {now}", "warning")
            self._show_chooser()
            return
        self.chosen = index
        self._show_chosen()
        if self.app.session.snapshot().trial is None:  # show it at once, from where the slider is
            self.time_s = float(self.slider.value)
            self.back.visible = True
        self._drawn = None

    def leave(self) -> None:
        """Back to the live robot (the last trial's whole trace stays drawn, as after a trial)."""
        if self.time_s is not None:
            self.time_s = None
            self._restore = True
        self._drawn = None
        self.back.visible = False

    def download(self, client, kind: str) -> bool:
        """Record the chosen trial and send it as ``<task>-trial-NNN.<kind>`` to ``client``; a refusal
        or failure is one notification there. Returns whether a file was sent."""
        snap = self.app.session.snapshot()
        f = self.chosen_trial()
        if f is None:
            notify(client, "Nothing to record", "no trial has finished yet", "warning")
            return False
        if not self._recording.acquire(blocking=False):
            notify(client, "Recording refused", "another recording is being made; try again in a moment",
                           "warning")
            return False
        try:
            rec = self.recordings.get((f.index, id(f.series)), self._maker(snap, f), f.series)
            content = rec.html.encode() if kind == "html" else rec.viser
            client.send_file_download(f"{rec.stem}.{kind}", content, save_immediately=True)
        except Exception as e:  # noqa: BLE001 - a failed recording must not take the app down
            log.exception("recording trial %s failed", f.index)
            notify(client, "Recording failed", f"trial {f.index}: {type(e).__name__}: {e}", "error")
            return False
        finally:
            self._recording.release()
        return True

    def _maker(self, snap: Snapshot, f: replay.Finished):
        """What records trial ``f`` (:mod:`cc_viz.viz.recordings` calls it once)."""
        def make():
            from cc_viz.viz import record

            return record.record(self.tape(snap, f.index), f.scene or snap.scene, low_poly=self.app.low_poly)
        return make

    def _record_ahead(self, snap: Snapshot) -> None:
        """Idle for ``recordings.idle_s`` after a trial: record the newest one for its download."""
        idle = snap.trial is None and snap.run_done >= snap.run_total
        now = time.monotonic()
        if not idle:
            self._idle_since = None
            return
        self._idle_since = self._idle_since or now
        last = self._shelf.get(snap.last_trial.index) if snap.last_trial is not None else None
        if last is not None and now - self._idle_since >= self.recordings.idle_s:
            self.recordings.ahead((last.index, id(last.series)), self._maker(snap, last), last.series)

    # ------------------------------------------------------------------ the trials held
    def chosen_trial(self) -> replay.Finished | None:
        return self._shelf.get(self.chosen) if self.chosen is not None else None

    def tape(self, snap: Snapshot, index: int | None = None) -> replay.Tape | None:
        """Trial ``index`` (default: the chosen one) as a tape (None: not held)."""
        f = self._shelf.get(self.chosen if index is None else index)
        if f is None:
            return None
        task, beliefs, velocity, lam = f.planned or (None,) * 4
        if task is None or task.contact_names != snap.task.contact_names:   # unseen: the learned ones
            task, beliefs, velocity, lam = snap.task, snap.beliefs, snap.approach_velocity, snap.lam
        s = f.series
        detected = {n: (f.detected_at_s[n], np.asarray(p, float)) for n, p in f.detected.items()}
        return replay.Tape(task=task, index=f.index, status=f.status, series=s, beliefs=dict(beliefs), lam=lam,
                           approach_velocity=dict(velocity), detected=detected, target_forces=dict(f.target_forces),
                           region_entries=f.region_entries)

    def _shelve(self, last, snap: Snapshot) -> None:
        row = next((r for r in snap.rows if r.index == last.index), None)
        planned = self._planned.get(last.index)
        self._shelf.add(replay.Finished(
            index=last.index, status=row.status if row else "finished", duration_s=float(last.series["t"][-1])
            if len(last.series["t"]) else 0.0, series=last.series, detected=dict(last.detected),
            target_forces=dict(last.target_forces), planned=planned[:4] if planned else None,
            scene=planned[4] if planned else snap.scene, detected_at_s=dict(last.detected_at_s),
            region_entries=tuple(last.region_entries)))

    def _show_chooser(self) -> None:
        """The chooser lists the trials held, the chosen one selected (on viser's event loop: a
        page's choice may be arriving there)."""
        def show() -> None:
            held = [self._shelf.get(i) for i in self._shelf.indices()]
            self._labels = {trial_label(f): f.index for f in held}
            chosen = self.chosen_trial()
            self.chooser.options = list(reversed(self._labels)) or [_NONE]   # newest first
            self.chooser.value = trial_label(chosen) if chosen is not None else _NONE
            self.chooser.disabled = chosen is None
        self.app._on_event_loop(show)
        self._show_chosen()

    def _show_chosen(self) -> None:
        f = self.chosen_trial()
        if f is None:
            self.info.content = "No finished trial yet."
            self.slider.disabled = True
            self.leave()
            return
        self.info.content = (f"Trial **{f.index}** of {len(self._labels)} held, {f.duration_s:.2f} s. Scrub it below "
                             "while no trial runs; download it as a page that plays it anywhere.")
        self.slider.max = max(round(f.duration_s, 2), 0.01)
        if self.slider.value > self.slider.max:
            self.slider.value = self.slider.max
        self.slider.disabled = False

    # ------------------------------------------------------------------ drawing (view thread)
    def frame(self, snap: Snapshot) -> bool:
        """Keep the folder in step with the session; draw the replay. True: the robot shows the
        replay (the app must not pose it from the snapshot)."""
        if snap.task_gen != self._task_gen:   # another task: its trials are gone
            self._planned, self.chosen, self._last = {}, None, None
            self._shelf.clear()
            self.recordings.clear()
            self._show_chooser()
            self._task_gen = snap.task_gen
        running = snap.trial.index if snap.trial is not None else None
        if running is not None and running != self._running:  # a trial starts (numbers restart after a reset)
            self._planned = {**{i: v for i, v in self._planned.items() if i == running - 1},
                             running: (snap.task, dict(snap.beliefs), dict(snap.approach_velocity), snap.lam,
                                       snap.scene)}
        self._running = running
        last = snap.last_trial
        if last is not self._last:
            if last is not None and "q" in last.series:
                self._shelve(last, snap)     # (again, harmlessly, if showing it failed last frame)
                self.chosen = last.index
            self._show_chooser()
            self._last = last                # shown: readers may wait for this
        self._record_ahead(snap)
        if self._restore:
            self.app._shown.pop("params", None)   # the app redraws the live beliefs and regions
            newest = self._shelf.get(last.index) if last is not None else None
            if newest is not None and snap.trial is None:
                self._draw(newest, float("inf"), snap)
        self._restore = False
        if self.time_s is None:
            return False
        f = self.chosen_trial()
        if snap.trial is not None or f is None:  # a trial started (or the task changed): live wins
            self.leave()
            self._restore = False
            return False
        self._draw(f, self.time_s, snap)
        return True

    def _draw(self, f: replay.Finished, time_s: float, snap: Snapshot) -> None:
        s = f.series
        if not len(s["t"]):
            return
        k = replay.step_at(s["t"], time_s)
        key = (id(f), k)
        if key == self._drawn:
            return
        if self._drawn is None and np.isfinite(time_s):
            self._draw_planned(f, snap)
        scene = f.scene or snap.scene
        if self._kin is None or self._kin.scene.model is not scene.model:
            self._kin = replay.Kinematics(scene)
        pose = self._kin.pose(s["q"][k])
        app = self.app
        app.view.update(types.SimpleNamespace(xpos=pose.xpos, xquat=pose.xquat))
        trace = app.trace
        trace.clear()
        for i in replay.trace_steps(s["t"], k):
            trace.append(s["p"][i], int(s["phase"][i]))
        trace.flush()
        self._drawn = key if np.isfinite(time_s) else None

    def _draw_planned(self, f: replay.Finished, snap: Snapshot) -> None:
        """The beliefs, regions on P and p_c the replayed trial planned with (the live ones when
        they were not seen)."""
        app = self.app
        if f.planned is None:
            app._shown.pop("params", None)
            return
        task, beliefs, velocity, lam = f.planned
        names = [n for n in task.contact_names if n in beliefs and n in app.beliefs]
        if names != list(snap.task.contact_names):   # another task's contacts: leave the live drawing
            return
        for n in names:
            app.beliefs[n].set_from_covariance(beliefs[n].mean, beliefs[n].cov, lam)
            app.normals[n].set_planned(beliefs[n].mean, app._path_model.normals.get(n))
        masks, p_c = app._path_model.regions(beliefs, lam, names, velocity)
        app.path.set_path(app._path_model.points, masks, contact_colors(len(names)), p_c)
