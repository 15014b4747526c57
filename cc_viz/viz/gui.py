"""The app's controls: viser GUI elements whose callbacks only post commands to the session.

Every callback is ``async def`` so viser runs them in arrival order on its event loop (plain
callbacks run on a thread pool in no fixed order), and commands from several browsers reach the
session's queue in the order the server received them. A refused value (``session.Refused``)
is reported to the client that sent it and the control is set back to the session's value.
Assigning ``.value`` from the server also fires callbacks, with ``event.client is None``: those
are the server's own syncs and are ignored.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import viser

from cc_viz.app.commands import Refused
from cc_viz.app.session import BETA_RANGE, CONFIDENCE_RANGE, FORCE_RANGE_N, MAX_TRIALS, SPEEDS, STD_RANGE_M, Session
from cc_viz.app.views import Snapshot
from cc_viz.control.policies import CONTROLLERS
from cc_viz.viz.notify import notify
from cc_viz.viz.upload_panel import UploadPanel

#: The docked panels' widths [px]: the controls' fit a vector field's three values ("-0.115") and the tables.
CONTROLS_WIDTH_PX, PLOTS_WIDTH_PX = 400, 320
SPEED_LABELS = {("max" if math.isinf(s) else f"{s:g}x"): s for s in SPEEDS}
CONTROLLER_HELP = {"framework": "framework (predict, slow down, learn)",
                   "reactive": "reactive (no prediction, switch on contact)",
                   "cautious": "cautious (whole path at approach speed)"}


def act(event, fn, *args, revert=None, control: str | None = None, **kwargs) -> str | None:
    """Run a session command for a person's GUI event; report a refusal to that person, naming
    ``control`` (the field's label) and what is allowed, and saying the field was set back.

    Returns the command's message, or None when it was refused or was a server-side sync.
    """
    if event.client is None:
        return None
    try:
        msg = fn(*args, **kwargs)
    except Refused as e:
        back = "; the field shows the accepted value again" if revert is not None else ""
        notify(event.client, f"{control} refused" if control else "Refused", f"{e}{back}", "warning")
        if revert is not None:
            revert()
        return None
    if "applies when" in msg:
        notify(event.client, "Applies at the next trial", msg)
    return msg


@dataclass
class ContactControls:
    """One expected contact's inputs (in its own folder)."""

    folder: object
    info: viser.GuiMarkdownHandle
    guess: viser.GuiVector3Handle
    std: viser.GuiVector3Handle
    force: viser.GuiNumberHandle
    beta: viser.GuiNumberHandle


@dataclass
class Controls:
    """Every control of the app (tests look them up here)."""

    status: viser.GuiMarkdownHandle
    progress: viser._gui_handles.GuiProgressBarHandle  # (viser does not export it by this name)
    trials: viser.GuiNumberHandle
    run_n: viser.GuiButtonHandle
    run_one: viser.GuiButtonHandle
    pause: viser.GuiButtonHandle
    step: viser.GuiButtonHandle
    reset_robot: viser.GuiButtonHandle
    reset_learning: viser.GuiButtonHandle
    speed: viser.GuiDropdownHandle
    controller: viser.GuiDropdownHandle
    export_json: viser.GuiButtonHandle
    export_csv: viser.GuiButtonHandle
    task: viser.GuiDropdownHandle
    confidence: viser.GuiSliderHandle
    lam: viser.GuiMarkdownHandle
    results: viser.GuiMarkdownHandle
    contacts_folder: object
    view: "ViewControls | None" = None
    environment_folder: object = None
    environment: dict[str, viser.GuiVector3Handle] = field(default_factory=dict)  # geom -> position input
    contacts: dict[str, ContactControls] = field(default_factory=dict)
    plots_trial: object = None     # tab containers for the charts
    plots_learning: object = None
    upload: object = None          # upload_panel.UploadPanel: "Your own task"


#: Camera presets: name -> (position relative to the look-at point [m], look-at point [m]); the
#: look-at is the workspace above the table (the "follow" preset looks at the tool instead).
CAMERA_PRESETS = {"front": ((1.6, 0.0, 0.35), (0.45, 0.0, 0.2)),
                  "side": ((0.0, -1.6, 0.35), (0.45, 0.0, 0.2)),
                  "top": ((0.001, 0.0, 1.8), (0.45, 0.0, 0.0)),
                  "follow": ((0.3, -0.3, 0.08), None)}
#: Keyboard commands: label -> (viser hotkey, what it does). Viser ignores them while a text
#: field has the focus, so typing a number never pauses the run.
HOTKEYS = {"Run / pause": ("space", "idle: run one trial; running: pause or resume"),
           "Step": ("arrowright", "advance a paused trial by 25 ms (starts one, paused, when idle)"),
           "Reset robot": ("backspace", "abort the running trial, robot to its start"),
           "Camera: front": ("1", "look along -x at the workspace"),
           "Camera: side": ("2", "look along +y"),
           "Camera: top": ("3", "look down"),
           "Camera: follow the tool": ("4", "keep the tool tip in view (orbit freely; another preset stops it)"),
           "Force arrows": ("F", "show / hide the wrist and contact force arrows")}


@dataclass
class ViewControls:
    """What this page shows (forces, camera) and the keyboard commands; the App wires them."""

    wrist_force: viser.GuiCheckboxHandle
    contact_forces: viser.GuiCheckboxHandle
    cameras: dict[str, viser.GuiButtonHandle]
    help: viser.GuiMarkdownHandle
    commands: dict[str, object]    # HOTKEYS label -> viser CommandHandle
    normals: viser.GuiCheckboxHandle | None = None   # each contact's surface normal drawn (shared)


def _speed_label(speed: float) -> str:
    return next(k for k, v in SPEED_LABELS.items() if v == speed)


def build(server: viser.ViserServer, session: Session) -> Controls:
    """Create the controls (main panel) and the plot panel; wire callbacks to ``session``."""
    gui = server.gui
    snap = session.snapshot()
    status = gui.add_markdown("**cc-viz** starting")
    progress = gui.add_progress_bar(0.0, visible=False)
    tabs = gui.add_tab_group()
    with tabs.add_tab("Run", viser.Icon.PLAYER_PLAY):
        trials = gui.add_number("Trials", 5, step=1, hint=f"Trials in a run (1-{MAX_TRIALS})")
        run_n = gui.add_button("Run trials", icon=viser.Icon.PLAYER_TRACK_NEXT, hint="Run that many trials")
        run_one = gui.add_button("Run one trial", icon=viser.Icon.PLAYER_PLAY)
        pause = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE, hint="Pause / resume the simulation")
        step = gui.add_button("Step", icon=viser.Icon.PLAYER_SKIP_FORWARD,
                              hint="Advance a paused trial by 25 ms (starts one, paused, when idle)")
        speed = gui.add_dropdown("Speed", tuple(SPEED_LABELS), initial_value=_speed_label(snap.speed),
                                 hint="Simulation speed; 1x is real time. Results do not depend on it.")
        controller = gui.add_dropdown("Controller", CONTROLLERS, initial_value=snap.controller,
                                      hint=" / ".join(CONTROLLER_HELP.values()))
        reset_robot = gui.add_button("Reset robot", icon=viser.Icon.ROBOT,
                                     hint="Abort the running trial (not learned from); robot to its start")
        reset_learning = gui.add_button("Reset learning", icon=viser.Icon.REFRESH,
                                        hint="Beliefs and approach velocities back to the initial guesses")
        export_json = gui.add_button("Download summary.json", icon=viser.Icon.DOWNLOAD)
        export_csv = gui.add_button("Download trials.csv", icon=viser.Icon.DOWNLOAD)
    with tabs.add_tab("Task", viser.Icon.SETTINGS):
        task = gui.add_dropdown("Task", tuple(session.choices), initial_value=snap.task_label)
        upload = UploadPanel(gui, session)
        confidence = gui.add_slider("Confidence", min=CONFIDENCE_RANGE[0], max=0.999, step=0.001,
                                    initial_value=snap.task.controller.confidence,
                                    hint="Probability mass of each anticipated-contact region")
        lam = gui.add_markdown(_lam_text(snap.lam))
        contacts_folder = gui.add_folder("Expected contacts")
        environment_folder = gui.add_folder("Move the environment")
    with tabs.add_tab("Results", viser.Icon.TABLE):
        results = gui.add_markdown("No trials yet.")
    with tabs.add_tab("View", viser.Icon.EYE):
        view = _build_view(gui)

    panel = gui.add_panel()
    plots_trial = panel.add_tab("This trial", viser.Icon.CHART_LINE)
    plots_learning = panel.add_tab("Across trials", viser.Icon.CHART_DOTS)
    panel.dock_left()
    panel.set_width(PLOTS_WIDTH_PX)
    gui.main_panel.set_width(CONTROLS_WIDTH_PX)
    gui.main_panel.dock_right()  # docked, not floating: it never covers the robot or a gizmo

    c = Controls(status=status, progress=progress, trials=trials, run_n=run_n, run_one=run_one, pause=pause,
                 step=step, reset_robot=reset_robot, reset_learning=reset_learning, speed=speed,
                 controller=controller, export_json=export_json, export_csv=export_csv, task=task,
                 confidence=confidence, lam=lam, results=results, contacts_folder=contacts_folder,
                 plots_trial=plots_trial, plots_learning=plots_learning, view=view,
                 environment_folder=environment_folder, upload=upload)
    _wire(server, session, c)
    return c


def _build_view(gui) -> ViewControls:
    wrist = gui.add_checkbox("Wrist force arrow", False, hint="The F/T sensor's force on the tool, 5 mm per N (the tool turns see-through)")
    contact = gui.add_checkbox("Contact forces and points", False,
                               hint="Each contact MuJoCo reports: its point and its force on the robot, 5 mm per N")
    normals = gui.add_checkbox("Contact normals", True,
                               hint="Each expected contact's surface normal, 8 cm: at its belief's mean as planned, "
                                    "then at the contact point once made (darker; grey once broken)")
    cameras = {}
    for name in CAMERA_PRESETS:
        label = "Follow the tool" if name == "follow" else name.capitalize()
        cameras[name] = gui.add_button(f"Camera: {label}", icon=viser.Icon.CAMERA)
    rows = "\n".join(f"| `{'Space' if k == 'space' else '→' if k == 'arrowright' else k.capitalize()}` | "
                      f"{label} | {what} |" for label, (k, what) in HOTKEYS.items())
    help_md = gui.add_markdown("**Keyboard** (not while typing in a field; Ctrl+K lists them)\n\n"
                               "| key | command | what |\n|---|---|---|\n" + rows)
    commands = {label: gui.add_command(label, description=what, hotkey=key)
                for label, (key, what) in HOTKEYS.items()}
    return ViewControls(wrist, contact, cameras, help_md, commands, normals)


def run_or_pause(session: Session) -> str:
    """The space key: idle, run one trial; otherwise pause or resume."""
    snap = session.snapshot()
    if snap.trial is None and snap.run_done >= snap.run_total:
        return session.run(1)
    return session.pause(not snap.paused)


def _lam_text(lam: float) -> str:
    return f"λ = **{lam:.3f}** (χ², 3 dof)"


def _wire(server: viser.ViserServer, session: Session, c: Controls) -> None:
    _wire_running(session, c)
    _wire_settings(session, c)
    _wire_downloads(session, c)


def _wire_running(session: Session, c: Controls) -> None:
    """The number of trials, Run/Pause/Step/Reset robot and their keyboard commands."""
    last_trials = {"value": int(c.trials.value)}

    @c.trials.on_update
    async def _(event) -> None:
        v = c.trials.value
        ok = isinstance(v, (int, float)) and math.isfinite(v) and float(v).is_integer() and 1 <= v <= MAX_TRIALS
        if event.client is None:
            return
        if not ok:
            notify(event.client, "Trials refused", f"number of trials must be a whole number in [1, {MAX_TRIALS}], "
                                                   f"got {v!r}; the field shows {last_trials['value']} again", "warning")
            c.trials.value = last_trials["value"]
        else:
            last_trials["value"] = int(v)

    @c.run_n.on_click
    async def _(event) -> None:
        act(event, session.run, c.trials.value)

    @c.run_one.on_click
    async def _(event) -> None:
        act(event, session.run, 1)

    @c.pause.on_click
    async def _(event) -> None:
        act(event, session.pause, not session.snapshot().paused)

    @c.step.on_click
    async def _(event) -> None:
        act(event, session.step)

    @c.reset_robot.on_click
    async def _(event) -> None:
        act(event, session.reset_robot)

    keys = c.view.commands
    for label, fn in (("Run / pause", lambda: run_or_pause(session)), ("Step", session.step),
                      ("Reset robot", session.reset_robot)):
        @keys[label].on_trigger
        async def _(event, fn=fn) -> None:
            act(event, fn)


def _wire_settings(session: Session, c: Controls) -> None:
    """Reset learning, speed, controller, task and confidence (a refused value is put back)."""
    @c.reset_learning.on_click
    async def _(event) -> None:
        msg = act(event, session.reset_learning)
        if msg and "applies" not in msg:
            notify(event.client, "Learning reset", "Beliefs and approach velocities are back to the initial guesses.")

    @c.speed.on_update
    async def _(event) -> None:
        def revert():
            c.speed.value = _speed_label(session.snapshot().speed)
        act(event, session.set_speed, SPEED_LABELS.get(c.speed.value, c.speed.value), revert=revert, control="Speed")

    @c.controller.on_update
    async def _(event) -> None:
        def revert():
            c.controller.value = session.snapshot().controller
        act(event, session.set_controller, c.controller.value, revert=revert, control="Controller")

    @c.task.on_update
    async def _(event) -> None:
        def revert():
            c.task.value = session.snapshot().task_label
        act(event, session.select_task, c.task.value, revert=revert, control="Task")

    @c.confidence.on_update
    async def _(event) -> None:
        def revert():
            c.confidence.value = session.accepted_task.controller.confidence
        if act(event, session.set_confidence, c.confidence.value, revert=revert, control="Confidence"):
            c.lam.content = _lam_text(session.accepted_task.lam)


def _wire_downloads(session: Session, c: Controls) -> None:
    @c.export_json.on_click
    async def _(event) -> None:
        if event.client is not None:
            summary, _csv = session.export()
            event.client.send_file_download("summary.json", summary.encode(), save_immediately=True)

    @c.export_csv.on_click
    async def _(event) -> None:
        if event.client is not None:
            _summary, table = session.export()
            event.client.send_file_download("trials.csv", table.encode(), save_immediately=True)


def build_contacts(server: viser.ViserServer, session: Session, c: Controls, snap: Snapshot, colors) -> None:
    """(Re)build the per-contact folders for the snapshot's task."""
    for cc in c.contacts.values():
        cc.folder.remove()
    c.contacts.clear()
    gui = server.gui
    with c.contacts_folder:
        for contact, rgb in zip(snap.task.contacts, colors):
            with gui.add_folder(contact.name) as folder:
                info = gui.add_markdown("")
                guess = gui.add_vector3("Guess [m]", contact.guess_m, step=0.001,
                                        hint="Initial belief mean (also draggable in the 3D view)")
                std0 = contact.std_m if contact.std_m is not None else tuple(np.sqrt(np.diag(contact.cov_m2)))
                # No min/max: the browser drops an out-of-range value silently; the session refuses it aloud.
                std = gui.add_vector3("Initial std [m]", tuple(std0), step=0.001,
                                      hint=f"Each axis in [{STD_RANGE_M[0]:g}, {STD_RANGE_M[1]:g}] m")
                force = gui.add_number("Target force [N]", contact.target_force_n, step=0.5, hint="In [%g, %g] N" % FORCE_RANGE_N)
                beta = gui.add_number("Beta [m/s/N]", contact.beta, step=1e-4, hint="In [%g, %g] m/s per N" % BETA_RANGE)
            cc = ContactControls(folder, info, guess, std, force, beta)
            c.contacts[contact.name] = cc
            _wire_contact(session, contact.name, cc)


def build_environment(server: viser.ViserServer, session: Session, c: Controls, snap: Snapshot) -> None:
    """(Re)build one position input per environment geom the task's contacts name."""
    for h in c.environment.values():
        h.remove()
    c.environment.clear()
    with c.environment_folder:
        for geom in snap.task.required_geoms:
            h = server.gui.add_vector3(f"{geom} [m]", tuple(float(x) for x in snap.geom_positions[geom]), step=0.001,
                                       hint="Where the geom is (its centre); also draggable in the 3D view. "
                                            "Moves apply before the next trial; the beliefs are not told.")
            c.environment[geom] = h

            @h.on_update
            async def _(event, geom=geom, h=h) -> None:
                def revert():
                    h.value = tuple(float(x) for x in session.snapshot().geom_positions[geom])
                act(event, session.move_geom, geom, h.value, revert=revert, control=f"Move the environment: {geom}")


def sync_environment(c: Controls, snap: Snapshot) -> None:
    for geom, h in c.environment.items():
        if geom in snap.geom_positions:
            h.value = tuple(float(x) for x in snap.geom_positions[geom])


def _wire_contact(session: Session, name: str, cc: ContactControls) -> None:
    def revert():
        sync_contact(cc, session.accepted_task.contact(name))

    for handle, key in ((cc.guess, "guess_m"), (cc.std, "std_m"), (cc.force, "target_force_n"), (cc.beta, "beta")):
        @handle.on_update
        async def _(event, handle=handle, key=key) -> None:  # defaults bind this iteration's pair
            act(event, session.set_contact, name, revert=revert, control=f"{name}: {handle.label}",
                **{key: handle.value})


def sync_contact(cc: ContactControls, contact) -> None:
    """Show the accepted values (fires callbacks with client None: ignored)."""
    cc.guess.value = tuple(float(x) for x in contact.guess_m)
    std = contact.std_m if contact.std_m is not None else tuple(np.sqrt(np.diag(contact.cov_m2)))
    cc.std.value = tuple(float(x) for x in std)
    cc.force.value = float(contact.target_force_n)
    cc.beta.value = float(contact.beta)


def sync(c: Controls, snap: Snapshot) -> None:
    """Make every control show the session's accepted state (another client may have changed it)."""
    c.speed.value = _speed_label(snap.speed)
    c.controller.value = snap.controller
    if snap.choices and tuple(c.task.options) != snap.choices:  # an upload added a task
        c.task.options = snap.choices
    c.task.value = snap.task_label
    c.confidence.value = float(snap.task.controller.confidence)
    c.lam.content = _lam_text(snap.lam)
    c.pause.label = "Resume" if snap.paused else "Pause"
    c.pause.icon = viser.Icon.PLAYER_PLAY if snap.paused else viser.Icon.PLAYER_PAUSE
    for contact in snap.task.contacts:
        if contact.name in c.contacts:
            sync_contact(c.contacts[contact.name], contact)
