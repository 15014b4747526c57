"""The Task tab's "Your own task": upload a task TOML and its environment from the page.

The checks and storage are :mod:`cc_viz.task.upload`'s; this module only moves files from viser's
upload button to it and reports to the page that uploaded: one notification per problem of a
refused upload (nothing changed), a note while a file waits for its partner, and one when the
task was added (the session's choices grow; every page's Task list follows from its snapshot).
"""

from __future__ import annotations

import asyncio
import logging
import threading

import viser

from cc_viz.app.commands import Refused
from cc_viz.app.session import Session
from cc_viz.task import unpack, upload
from cc_viz.viz.notify import notify

log = logging.getLogger(__name__)

#: Problems shown one notification each; the rest are counted in the last one.
MAX_NOTIFICATIONS = 8


def help_markdown() -> str:
    return ("Upload a task TOML and the MJCF environment it names, one after the other or both in one `.zip` "
            f"(a TOML naming a built-in scene, {' or '.join(upload.builtin_scenes())}, needs no XML). At most "
            f"{unpack.MAX_FILE_BYTES // 1_000_000} MB a file; primitive geoms only, no `<include>` or mesh and "
            "texture files. Checked like `--task`; an accepted task joins every page's Task list as *upload: name*.")


class UploadPanel:
    """The upload button and its help; one :class:`upload.Pending` per page."""

    def __init__(self, gui, session: Session):
        self.session = session
        with gui.add_folder("Your own task"):
            self.help = gui.add_markdown(help_markdown())
            self.button = gui.add_upload_button("Upload .toml / .xml / .zip", icon=viser.Icon.UPLOAD,
                                                mime_type=".toml,.xml,.zip",
                                                hint="A task TOML, its environment XML, or a .zip with both")
        self._pending: dict[int, upload.Pending] = {}
        self._lock = threading.Lock()   # uploads are handled on worker threads

        @self.button.on_upload
        async def _(event) -> None:
            if event.client is None:
                return
            # Read the file at once: the handle's value is shared and the next upload replaces it.
            f = event.target.value
            await asyncio.get_running_loop().run_in_executor(None, self.receive, event.client, f.name, f.content)

    def forget(self, client_id: int) -> None:
        """A page closed: drop what it held."""
        with self._lock:
            self._pending.pop(client_id, None)

    def receive(self, client, name: str, content: bytes) -> str | None:
        """Handle one uploaded file from ``client``; returns the new task's label when one was added."""
        try:
            try:
                unpacked = upload.prepare(name, content)  # parsed outside the lock: other pages' uploads never wait
            except unpack.UploadError:
                with self._lock:
                    self._pending.pop(client.client_id, None)
                raise
            with self._lock:
                files, waiting = self._pending.setdefault(client.client_id, upload.Pending()).hold(unpacked)
            if files is None:
                notify(client, "Upload held", waiting)
                return None
            if self.session.upload_dir is None:
                raise Refused("this app keeps no run directory (--out), where uploads are checked and kept")
            label = upload.accept_and_add(files, self.session.upload_dir, self.session.add_task)
        except unpack.UploadError as e:
            self._refused(client, name, e.problems)
            return None
        except Refused as e:
            self._refused(client, name, [str(e)])
            return None
        except Exception as e:  # noqa: BLE001 - a stranger's file must never stop the app
            log.exception("upload of %s failed", name)
            notify(client, f"Upload of {name} failed", f"{type(e).__name__}: {e}. Nothing was changed.", "error")
            return None
        notify(client, "Task added", f"{label}: choose it in the Task list (every page has it now)")
        return label

    def _refused(self, client, name: str, problems: list[str]) -> None:
        shown = problems[:MAX_NOTIFICATIONS]
        if len(problems) > len(shown):
            shown[-1] += f" (and {len(problems) - len(shown)} more)"
        for line in shown:
            notify(client, f"Upload refused: {name}", line, "warning")
