"""The replay recordings the app has made, kept for the next download, and made ahead when idle.

Recording a trial (:func:`cc_viz.viz.record.record`) takes seconds: the trial is re-drawn frame by
frame. The page's two downloads (.html and .viser) are the same recording, so it is made once per
trial and kept (the latest :data:`KEEP`); and once the session has been idle for
:attr:`Recordings.idle_s` after a trial, the newest trial is recorded ahead on a daemon thread, so
that a download clicked then is sent at once. A download asked for while its recording is being
made (ahead or for another page) waits for that one instead of making a second.

A key names a trial's data: (trial number, the id of its series); an older trial thinned by the
shelf has new series and is recorded anew.
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from concurrent.futures import Future
from typing import Callable

log = logging.getLogger(__name__)

#: Recordings kept (a full-mesh one is ~2 MB).
KEEP = 3


class Recordings:
    """Recordings by key, made once (see the module docstring).

    Attributes:
        idle_s: how long the session must be idle before the newest trial is recorded ahead
            (``math.inf``: never, as tests of a failing recording need).
        made: how many recordings were made (for tests).
    """

    def __init__(self, idle_s: float = 1.0):
        self.idle_s = idle_s
        self.made = 0
        self._lock = threading.Lock()
        self._done: OrderedDict = OrderedDict()   # key -> (Recording, the series kept alive for its id)
        self._jobs: dict = {}                     # key -> Future of the recording being made

    def cached(self, key):
        with self._lock:
            hit = self._done.get(key)
            return hit[0] if hit else None

    def get(self, key, make: Callable[[], object], keep_alive=None):
        """The recording of ``key``: kept, being made (waited for), or made now by ``make()`` in
        this thread. ``make``'s exception is raised to every caller waiting for it."""
        with self._lock:
            hit = self._done.get(key)
            if hit is not None:
                self._done.move_to_end(key)
                return hit[0]
            job = self._jobs.get(key)
            mine = job is None
            if mine:
                job = self._jobs[key] = Future()
        if not mine:
            return job.result()
        try:
            rec = make()
        except BaseException as e:
            job.set_exception(e)
            raise
        finally:
            with self._lock:
                self._jobs.pop(key, None)
        with self._lock:
            self.made += 1
            self._done[key] = (rec, keep_alive)
            while len(self._done) > KEEP:
                self._done.popitem(last=False)
        job.set_result(rec)
        return rec

    def busy(self, key) -> bool:
        with self._lock:
            return key in self._jobs

    def ahead(self, key, make: Callable[[], object], keep_alive=None) -> bool:
        """Record ``key`` on a daemon thread unless it is kept or being made; True if started.
        A failure is logged once (a download asked for later makes it again and reports it)."""
        with self._lock:
            if key in self._done or key in self._jobs:
                return False

        def run() -> None:
            try:
                self.get(key, make, keep_alive)
            except Exception:  # noqa: BLE001 - ahead of time: the download that needs it reports it
                log.info("recording %s ahead failed", key, exc_info=True)
        threading.Thread(target=run, name="cc-viz-record-ahead", daemon=True).start()
        return True

    def clear(self) -> None:
        with self._lock:
            self._done.clear()
