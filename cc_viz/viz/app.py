"""The browser app behind ``python app.py`` (served by :mod:`cc_viz.viz.serve`): a viser server
showing and steering one Session.

The session (``cc_viz.app.session``) owns the experiment and its simulation thread. This module only
reads its snapshots and draws them: one view thread pushes the scene ~30 times a second (the
robot's links in one ``server.atomic()`` block), and the charts at most :data:`PLOT_HZ` times a
second. Every browser sees the same scene and GUI (viser's shared ``server.scene``/``server.gui``), so several people
can watch and steer one session; a browser closing changes nothing for the others.

The parts of the page: :mod:`~cc_viz.viz.handles` (the guess and surface drag handles),
:mod:`~cc_viz.viz.page_view` (force toggles, camera presets, following the tool),
:mod:`~cc_viz.viz.path_model` (P and the regions drawn on it), :mod:`~cc_viz.viz.status_text`
(results table, status line), :mod:`~cc_viz.viz.gui` (the controls); this module syncs them
with each snapshot.

In-process use (tests)::

    app = start(cli_args.Args(port=0, low_poly=True), speed=math.inf)
    app.controls.run_one ...  # or app.session.run(1)
    app.stop()
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import types

import numpy as np
import viser

from cc_viz.app.session import Session
from cc_viz.app.views import Notice, Snapshot
from cc_viz.viz import gui as gui_mod
from cc_viz.viz.handles import Handles
from cc_viz.viz.notify import notify
from cc_viz.viz.overlays import BeliefOverlay, NormalOverlay, PathOverlay
from cc_viz.viz.page_view import PageView
from cc_viz.viz.path_model import PathModel, contact_colors
from cc_viz.viz.plots import LearningPlots, TrialPlots
from cc_viz.viz.replay_panel import ReplayPanel
from cc_viz.viz.scene_view import SceneView
from cc_viz.viz.status_text import results_markdown, status_markdown
from cc_viz.viz.trace_overlays import ForceOverlay, TraceOverlay

log = logging.getLogger(__name__)

SCENE_HZ = 30.0
PLOT_HZ = 10.0
STATUS_HZ = 5.0
#: The view thread's least wait between two frames [s] (see App._loop).
MIN_GAP_S = 0.02
#: Every TRACE_STRIDE-th control step goes into the 3-D end-effector trace (10 ms).
TRACE_STRIDE = 10


class App(Handles, PageView):
    """The viser front end of a session. Construct, then :meth:`start`; :meth:`stop` frees the port.

    Attributes:
        server, session, controls (:class:`gui.Controls`), trial_plots, learning_plots, beliefs
        (contact -> BeliefOverlay), normals (contact -> NormalOverlay, nodes /contacts/<name>/normal
        and /contacts/<name>/normal_at_contact), path (PathOverlay), trace (TraceOverlay), gizmos (contact ->
        transform controls of its initial guess), notices_shown (every Notice pushed to clients).
    """

    def __init__(self, server: viser.ViserServer, session: Session, low_poly: bool = False):
        self.server = server
        self.session = session
        self.low_poly = low_poly
        self.controls = gui_mod.build(server, session)
        self.view: SceneView | None = None
        self.beliefs: dict[str, BeliefOverlay] = {}
        self.normals: dict[str, NormalOverlay] = {}
        self._normal_in_tool = False   # a made contact's normal runs up the tool (drawn see-through)
        self.gizmos: dict[str, viser.TransformControlsHandle] = {}
        self.env_gizmos: dict[str, viser.TransformControlsHandle] = {}   # geom -> its move handle
        self._env_dragging: set[str] = set()
        self.path: PathOverlay | None = None
        self.trace: TraceOverlay | None = None
        self.trial_plots: TrialPlots | None = None
        self.learning_plots: LearningPlots | None = None
        self.notices_shown: list[Notice] = []
        self.frames = 0
        self._path_model: PathModel | None = None
        self._dragging: dict[str, np.ndarray] = {}   # contact -> guess being dragged [m]
        self._drag_lock = threading.Lock()
        self._draw_lock = threading.Lock()
        self._shown: dict[str, object] = {}
        self._last_plot = self._last_status = self._last_trace_flush = 0.0
        self._trace_trial = None
        self._trace_k = 0
        self._notice_seq = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._frame_error_logged = False
        self._drawn_task_gen: int | None = None
        self.forces = ForceOverlay(server, "/forces")
        self._following: dict[int, np.ndarray] = {}   # client id -> tool position last followed [m]
        self._wire_view(self.controls.view)
        self.replay = ReplayPanel(self)
        self.frame()  # draw the first state before anyone connects

    # ------------------------------------------------------------------ lifecycle
    @property
    def port(self) -> int:
        return self.server.get_port()

    @property
    def shown_task_gen(self) -> int | None:
        """The session's task generation whose scene, overlays and controls are completely drawn."""
        return self._drawn_task_gen

    def start(self) -> "App":
        self._thread = threading.Thread(target=self._loop, name="cc-viz-view", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop drawing, the simulation thread and the server (frees the port)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5.0)
        self.session.stop()
        self.server.stop()

    def _loop(self) -> None:
        period = 1.0 / SCENE_HZ
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                self.frame()
                self._frame_error_logged = False
            except Exception:  # noqa: BLE001 - a drawing bug must not stop the app
                if not self._frame_error_logged:
                    log.exception("drawing a frame failed")
                    self._frame_error_logged = True
            self.server.flush()  # send this frame now, while this thread waits
            # At least MIN_GAP_S between frames: a frame slower than the period (a loaded machine)
            # must not start the next at once, or viser's sender and the pages fall behind.
            self._stop.wait(max(MIN_GAP_S, period - (time.monotonic() - t0)))

    def _on_event_loop(self, fn, *args) -> None:
        """Run fn on viser's event loop and wait for it. The GUI callbacks run there too and read
        the value a browser just sent from the shared control: setting controls from this thread
        could overwrite that value between viser storing it and the callback reading it."""
        loop = self.server.get_event_loop()
        try:
            on_loop = asyncio.get_running_loop() is loop
        except RuntimeError:  # not in any event loop: the view thread or a test
            on_loop = False
        if on_loop or not loop.is_running():
            fn(*args)
            return

        async def call():
            fn(*args)
        asyncio.run_coroutine_threadsafe(call(), loop).result(timeout=5.0)

    # ------------------------------------------------------------------ one frame
    def frame(self) -> None:
        """Draw the session's latest snapshot (called ~30 times a second by the view thread)."""
        snap = self.session.snapshot()
        now = time.monotonic()
        if self._shown.get("task_gen") != snap.task_gen:
            self._rebuild(snap)
        params_key = (snap.params_gen, snap.lam, id(snap.task))
        replaying = self.replay.frame(snap)  # True: the replay poses the robot, not the snapshot
        # Each part groups its own updates (the robot's links in one atomic block, each overlay in
        # its own): viser sends nothing to any page while an atomic block is open, and one block
        # around the whole frame kept it open 54 % of the time on a loaded machine.
        if self.view.scene is not snap.scene:  # an environment geom moved: the scene was recompiled
            self.view.update_env(snap.scene)
            self._sync_env_handles(snap)
        if not replaying:
            self.view.update(types.SimpleNamespace(xpos=snap.xpos, xquat=snap.xquat))
        if self._shown.get("params") != params_key:
            self._draw_params(snap)
            self._shown["params"] = params_key
        self._draw_trace(snap, now)
        self._draw_true_points(snap)
        self._draw_normals_at_contact(snap)
        self.forces.update(snap.ee_position_m, snap.wrist_force_n, snap.contacts)
        self._follow(snap.ee_position_m)  # per-client messages (each client's own camera)
        if now - self._last_plot >= 1.0 / PLOT_HZ:
            self._draw_trial_plots(snap)
            self._last_plot = now
        if self._shown.get("rows") is not snap.rows:
            self._draw_rows(snap)
            self._shown["rows"] = snap.rows
        if now - self._last_status >= 1.0 / STATUS_HZ:
            self._draw_status(snap)
            self._last_status = now
        sync_key = (snap.speed, snap.controller, snap.task_label, snap.paused, snap.params_gen, snap.lam, snap.choices)
        if self._shown.get("sync") != sync_key:
            self._on_event_loop(gui_mod.sync, self.controls, snap)
            self._shown["sync"] = sync_key
        self._push_notices()
        self._drawn_task_gen = snap.task_gen
        self.frames += 1

    def _rebuild(self, snap: Snapshot) -> None:
        """A new task: new scene nodes, overlays, guess gizmos, contact controls and charts."""
        for h in [self.view, self.path, self.trace, *self.beliefs.values(), *self.normals.values(),
                  *self.gizmos.values(), self.trial_plots, self.learning_plots]:
            if h is not None:
                h.remove()
        names = snap.task.contact_names
        colors = contact_colors(len(names))
        self.view = SceneView(self.server, snap.scene, low_poly=self.low_poly)
        self._tool_opacity()
        self.beliefs = {n: BeliefOverlay(self.server, f"/beliefs/{n}", c) for n, c in zip(names, colors)}
        self.normals = {n: NormalOverlay(self.server, f"/contacts/{n}", c) for n, c in zip(names, colors)}
        self._show_normals()
        self.path = PathOverlay(self.server, "/path")
        self.trace = TraceOverlay(self.server, "/trace", max_points=int(snap.task.controller.timeout_s * 1000
                                                                          / TRACE_STRIDE) + 10,
                                  flush_every=10**9)
        self._path_model = PathModel(snap.task, snap.scene)
        self._add_guess_handles(snap)
        gui_mod.build_contacts(self.server, self.session, self.controls, snap, colors)
        self._add_env_handles(snap)
        gui_mod.build_environment(self.server, self.session, self.controls, snap)
        with self.controls.plots_trial:
            self.trial_plots = TrialPlots(self.server.gui, {c.name: c.target_force_n for c in snap.task.contacts})
        with self.controls.plots_learning:
            self.learning_plots = LearningPlots(self.server.gui, names, colors)
        self._trace_trial, self._trace_k = None, 0
        self._shown = {"task_gen": snap.task_gen}

    def _draw_params(self, snap: Snapshot, beliefs=None) -> None:
        """Ellipsoids, regions on P, p_c, guess gizmos and the per-contact info lines."""
        with self._draw_lock:  # the view thread and drag callbacks both redraw these
            self._draw_params_locked(snap, beliefs)

    def _draw_params_locked(self, snap: Snapshot, beliefs=None) -> None:
        beliefs = beliefs if beliefs is not None else self._beliefs_for_display(snap)
        names = snap.task.contact_names
        for name in names:
            b = beliefs[name]
            self.beliefs[name].set_from_covariance(b.mean, b.cov, snap.lam)
            self.normals[name].set_planned(b.mean, self._path_model.normals.get(name))
        masks, p_c = self._path_model.regions(beliefs, snap.lam, names, snap.approach_velocity)
        self.path.set_path(self._path_model.points, masks, contact_colors(len(names)), p_c)
        with self._drag_lock:
            dragging = set(self._dragging)
        accepted = self.session.accepted_task  # newer than the snapshot right after a drag ends
        for contact in snap.task.contacts:
            if contact.name not in dragging and contact.name in accepted.contact_names:
                self.gizmos[contact.name].position = accepted.contact(contact.name).guess_m
        vel = snap.approach_velocity
        for contact in snap.task.contacts:
            b = beliefs[contact.name]
            cc = self.controls.contacts.get(contact.name)
            if cc is not None:
                mean = ", ".join(f"{x:.3f}" for x in b.mean)
                std = ", ".join(f"{1e3 * x:.1f}" for x in b.std)
                v = vel.get(contact.name, float("nan"))
                cc.info.content = f"belief mean ({mean}) m, std ({std}) mm; next approach {v:.3f} m/s"

    def _draw_trace(self, snap: Snapshot, now: float) -> None:
        view = snap.trial
        if view is None:
            return
        if self._trace_trial != view.index:
            self.trace.clear()
            self._trace_trial, self._trace_k = view.index, 0
        k = view.k
        if k > self._trace_k:
            idx = np.arange(self._trace_k, k, TRACE_STRIDE)
            for i in idx:
                self.trace.append(view.series["p"][i], int(view.series["phase"][i]))
            self._trace_k = int(idx[-1]) + TRACE_STRIDE if len(idx) else self._trace_k
        if now - self._last_trace_flush >= 1.0 / PLOT_HZ:
            self.trace.flush()
            self._last_trace_flush = now

    def _draw_true_points(self, snap: Snapshot) -> None:
        counts = {n: len(p) for n, p in snap.true_points.items()}
        if self._shown.get("true_points") == counts:
            return
        for name, pts in snap.true_points.items():
            overlay = self.beliefs[name]
            overlay.clear_true_points()
            for p in pts:
                overlay.add_true_point(p)
        self._shown["true_points"] = counts

    def _draw_normals_at_contact(self, snap: Snapshot) -> None:
        """Each contact the trial being run (else the last one) has made: its normal at the contact
        point, grey once broken."""
        view = snap.trial if snap.trial is not None else snap.last_trial
        for name, overlay in self.normals.items():
            if view is None:
                overlay.set_at_contact(None, None)
            else:
                overlay.set_at_contact(view.contact_points.get(name), view.normals.get(name),
                                       name in view.released_at_s)
        in_tool = any(o.runs_up(snap.ee_position_m) for o in self.normals.values())
        if in_tool != self._normal_in_tool:  # the tool see-through while a normal runs up it
            self._normal_in_tool = in_tool
            self._tool_opacity()

    def _draw_trial_plots(self, snap: Snapshot) -> None:
        view = snap.trial if snap.trial is not None else snap.last_trial
        if view is None:
            return
        key = (view.index, view.k, view is snap.last_trial)
        if self._shown.get("trial_plot") == key:
            return
        self.trial_plots.update(view.series, view.k, view.target_forces)
        self._shown["trial_plot"] = key

    def _draw_rows(self, snap: Snapshot) -> None:
        self.learning_plots.update(snap.rows)
        self.controls.results.content = results_markdown(snap)

    def _draw_status(self, snap: Snapshot) -> None:
        c = self.controls
        text = status_markdown(snap)
        if self._shown.get("status") != text:
            c.status.content = text
            self._shown["status"] = text
        running = snap.run_total > 0 and snap.run_done < snap.run_total
        if running:
            frac = 0.0
            if snap.trial is not None:
                frac = min(snap.trial.t / max(snap.task.duration_s, 1e-3), 0.99)
            c.progress.value = float(100.0 * (snap.run_done + frac) / snap.run_total)
        c.progress.visible = running

    def _push_notices(self) -> None:
        notices = self.session.notices_since(self._notice_seq)
        if not notices:
            return
        clients = list(self.server.get_clients().values())
        for n in notices:
            for client in clients:
                try:
                    notify(client, n.title, n.body, n.level)
                except Exception:  # noqa: BLE001 - a client that just left
                    log.debug("notification to a closing client failed", exc_info=True)
            self.notices_shown.append(n)
            self._notice_seq = n.seq


# ---------------------------------------------------------------------- entry points
def start(args, *, speed: float = 1.0) -> App:
    """Start a session and its app on ``args.host``/``args.port`` (0: a free port); returns at once.
    Finished trials are saved under ``args.out`` (None: not saved) and, with ``args.resume``, in
    that run directory, which the session continues.

    Raises:
        session.Refused: the task or the resume directory cannot be loaded (message says why);
            raised before the server starts.
    """
    session = Session(task=args.task, controller=args.controller, seed=args.seed, speed=speed, out=args.out,
                      resume=args.resume)
    server = viser.ViserServer(host=args.host, port=args.port, verbose=False)
    try:
        app = App(server, session, low_poly=args.low_poly)
    except Exception:
        server.stop()
        raise
    session.start()
    return app.start()


