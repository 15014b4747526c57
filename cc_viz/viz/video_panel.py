"""The app's "Download trial (.mp4)" button: an mp4 of the chosen trial, written in the background.

The button sits in the "Record and replay" folder (:mod:`cc_viz.viz.replay_panel`) and films the
trial chosen there (each trial that finishes is chosen; any other held trial can be). The video is
written as ``--video`` writes it (:func:`cc_viz.viz.video.write_video`: MuJoCo's offscreen renderer
in a child process, the belief regions and P drawn, H.264 by PyAV) on a worker thread, so the page
and the simulation go on; the page that clicked sees a notification with a spinner while it is
written, then the file arrives as a download and the notification says how long it is. One video
at a time for the whole app. A refusal (no trial yet, another video being written) or a failure
(no EGL/OSMesa: the message names the Debian packages; PyAV missing; a render error) is one
notification on that page, and the app serves on.
"""

from __future__ import annotations

import logging
import pathlib
import tempfile
import threading

import viser

from cc_viz.viz.notify import notify

log = logging.getLogger(__name__)


class VideoPanel:
    """The mp4 button of the app ``app``, in the replay panel ``replay`` (which chooses the trial).

    Attributes:
        button: the GUI button.
        sent: (file name, size [bytes]) of each video sent (for tests).
    """

    def __init__(self, app, replay) -> None:
        self.app, self.replay = app, replay
        with replay.folder:
            self.button = app.server.gui.add_button(
                "Download trial (.mp4)", icon=viser.Icon.MOVIE,
                hint="A video of the chosen trial (robot, belief regions, P, trace), written in the background")
        self.sent: list[tuple[str, int]] = []
        self._busy = threading.Lock()

        @self.button.on_click
        def _(event) -> None:  # plain def: off the event loop (the work itself is on a worker thread)
            if event.client is not None:
                self.start(event.client)

    def start(self, client) -> threading.Thread | None:
        """Begin writing the chosen trial's video for ``client``; the worker thread, or None if
        refused (one notification on ``client``)."""
        panel = self.replay
        f = panel.chosen_trial()
        if f is None:
            notify(client, "Nothing to film", "no trial has finished yet", "warning")
            return None
        if not self._busy.acquire(blocking=False):
            notify(client, "Video refused", "another video is being written; try again when it is done", "warning")
            return None
        try:
            snap = self.app.session.snapshot()
            tape, scene = panel.tape(snap, f.index), f.scene or snap.scene
            note = client.add_notification("Writing the video", f"trial {f.index} ({f.duration_s:.1f} s of simulation): "
                                           "rendering off-screen, the download starts when it is done",
                                           loading=True, with_close_button=False)
            worker = threading.Thread(target=self._write, args=(client, note, tape, scene), name="cc-viz-video",
                                      daemon=True)
            worker.start()
        except Exception as e:  # noqa: BLE001 - whatever failed, the lock is released and the page told
            self._busy.release()
            log.exception("starting the video of trial %s failed", f.index)
            notify(client, "Video failed", f"trial {f.index}: {type(e).__name__}: {e}", "error")
            return None
        return worker

    def _write(self, client, note, tape, scene) -> None:
        from cc_viz.viz import video

        try:
            with tempfile.TemporaryDirectory(prefix="cc_viz-app-video-") as tmp:
                path = video.write_video(tape, scene, pathlib.Path(tmp) / video.file_name(tape.task.name, tape.index))
                data = path.read_bytes()
            client.send_file_download(path.name, data, save_immediately=True)
            self.sent.append((path.name, len(data)))
            if note is not None:   # (a stand-in client may return none)
                note.title = "Video written"
                note.body = f"{path.name}: {len(data) / 1e6:.1f} MB, {tape.duration_s:.1f} s at {video.FPS:g} frames/s"
                note.loading, note.with_close_button, note.auto_close_seconds = False, True, 8.0
        except Exception as e:  # noqa: BLE001 - no video must cost the app
            log.warning("video of trial %s failed: %s: %s", tape.index, type(e).__name__, e)
            _remove(note)
            try:
                notify(client, "Video failed", f"trial {tape.index}: {type(e).__name__}: {e}", "error")
            except Exception:  # noqa: BLE001 - the page has gone
                log.debug("the page that asked for the video has gone", exc_info=True)
        finally:
            self._busy.release()


def _remove(note) -> None:
    try:
        if note is not None:
            note.remove()
    except Exception:  # noqa: BLE001 - the page has gone
        log.debug("removing a notification failed", exc_info=True)
