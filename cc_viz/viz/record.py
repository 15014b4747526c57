"""Record a finished trial as a ``.viser`` file and one standalone HTML page that replays it.

The trial is re-drawn frame by frame from its :class:`cc_viz.batch.replay.Tape` on a private viser
server (port 0, loopback, no clients; stopped at the end) with the app's own drawing code: the
robot (:class:`SceneView`, posed from the recorded joint angles by forward kinematics), each
contact's belief region and mean, P with the parts inside the regions and p_c, the tool's trace
coloured by phase (one new piece per frame, so a file grows linearly with the trial), and each true
contact point from the moment it was met. Between frames the recording sleeps 1/fps s: the page
plays the trial in simulated time. viser records only scene messages, not the GUI, so the page
carries the trial's charts itself: its series and a script that draws them and follows the
playhead (:mod:`cc_viz.viz.replay_charts`), in a panel over the viewer.

``python app.py --headless --record`` writes both files for every trial into the run directory;
the app's "Record and replay" folder sends them to the browser (:mod:`cc_viz.viz.replay_panel`).
"""

from __future__ import annotations

import base64
import contextlib
import io
import pathlib
from dataclasses import dataclass

import numpy as np
import viser

from cc_viz.batch import replay
from cc_viz.batch.replay import Tape
from cc_viz.viz import mesh_lod
from cc_viz.viz.overlays import BeliefOverlay, PathOverlay
from cc_viz.viz.trace_overlays import PHASE_COLORS
from cc_viz.viz.path_model import PathModel, contact_colors
from cc_viz.viz.scene_view import SceneView, set_default_camera

TRACE_PX = 3.0


@dataclass(frozen=True)
class Recording:
    """One trial's recording: ``viser`` (the .viser file's bytes), ``html`` (the standalone page),
    ``frames`` drawn and the simulated ``duration_s`` they span."""

    stem: str
    viser: bytes
    html: str
    frames: int
    duration_s: float

    def write(self, directory: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
        """Write ``<stem>.viser`` and ``<stem>.html`` into ``directory``; returns their paths."""
        from cc_viz.util.atomic import write_atomic

        directory = pathlib.Path(directory)
        vpath, hpath = directory / f"{self.stem}.viser", directory / f"{self.stem}.html"
        write_atomic(vpath, self.viser)
        write_atomic(hpath, self.html)
        return vpath, hpath


def record(tape: Tape, scene, *, fps: float = replay.DEFAULT_FPS, low_poly: bool = True) -> Recording:
    """Draw ``tape`` on its compiled ``scene`` into a recording.

    Args:
        low_poly: the Panda's collision meshes (a page of ~1.3 MB) instead of the visual ones.

    Raises:
        ValueError: the trial cannot be replayed (no joint angles, say), naming what is missing.
    """
    tape.check()
    with contextlib.redirect_stdout(io.StringIO()):  # viser's banner and "stopped" line: not for a batch run's output
        server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        try:
            frames = _draw(server, tape, scene, fps, low_poly)
        finally:
            server.stop()
    data, n = frames
    return Recording(stem=replay.file_stem(tape.task.name, tape.index), viser=data,
                     html=standalone_html(data, charts_html(tape)), frames=n, duration_s=tape.duration_s)


def _draw(server: viser.ViserServer, tape: Tape, scene, fps: float, low_poly: bool) -> tuple[bytes, int]:

    names = tape.task.contact_names
    colors = contact_colors(len(names))
    view = SceneView(server, scene, low_poly=low_poly, simplify_m=None if low_poly else mesh_lod.RECORD_CELL_M)
    beliefs = {n: BeliefOverlay(server, f"/beliefs/{n}", c) for n, c in zip(names, colors)}
    for n in names:
        if n in tape.beliefs:
            b = tape.beliefs[n]
            beliefs[n].set_from_covariance(b.mean, b.cov, tape.lam)
    if all(n in tape.beliefs for n in names):
        path = PathModel(tape.task)
        masks, p_c = path.regions(tape.beliefs, tape.lam, names, tape.approach_velocity)
        PathOverlay(server, "/path").set_path(path.points, masks, colors, p_c)
    kin = replay.Kinematics(scene)
    s = tape.series
    steps = replay.frame_steps(s["t"], fps)
    serializer = server.get_scene_serializer()
    set_default_camera(server)  # again, as recorded messages: the page ignores the snapshot's initial camera
    shown_points: set[str] = set()
    last, stride = 0, replay.trace_stride(s["t"])   # one point per 10 ms of a full or a thinned series
    for i, k in enumerate(steps):
        if i:
            serializer.insert_sleep(float(s["t"][k] - s["t"][steps[i - 1]]))
        view.update(kin.pose(s["q"][k]))
        last = _trace_piece(server, s, last, int(k), i, stride)
        for name, (t_hit, p) in tape.detected.items():
            if name not in shown_points and name in beliefs and s["t"][k] >= t_hit:
                beliefs[name].add_true_point(p)
                shown_points.add(name)
    return serializer.serialize(), len(steps)


def _trace_piece(server: viser.ViserServer, s: dict, start: int, k: int, i: int, stride: int) -> int:
    """The trace from step ``start`` to ``k`` as one new node; returns where the next piece starts."""
    idx = np.arange(start, k + 1, stride)
    if len(idx) == 0 or idx[-1] != k:
        idx = np.append(idx, k)
    if len(idx) < 2:
        return start
    pts = s["p"][idx].astype(np.float32)
    ph = s["phase"][idx[1:]].astype(int)
    rgb = PHASE_COLORS[np.clip(ph, 0, len(PHASE_COLORS) - 1)]
    server.scene.add_line_segments(f"/trace/{i:05d}", np.stack([pts[:-1], pts[1:]], axis=1),
                                   np.repeat(rgb[:, None, :], 2, axis=1), thickness=TRACE_PX,
                                   thickness_units="screen")
    return k


def charts_html(tape: Tape) -> str:
    """The panel of the trial's charts, drawn in the page and following its playhead
    (:mod:`cc_viz.viz.replay_charts`)."""
    from cc_viz.viz import replay_charts

    return replay_charts.charts_html(tape)


def standalone_html(viser_bytes: bytes, extra_body: str = "") -> str:
    """viser's self-contained client page playing ``viser_bytes`` (what ``StateSerializer.as_html``
    builds, which cannot be used here: it serializes again, and a serializer serializes once),
    with ``extra_body`` added at the end of the body."""
    client = (pathlib.Path(viser.__file__).parent / "client" / "build" / "index.html").read_text()
    b64 = base64.b64encode(viser_bytes).decode("ascii")
    inject = f'<script>window.__VISER_EMBED_DATA__="{b64}";window.__VISER_EMBED_CONFIG__={{darkMode:false}};</script>'
    head = client.index("</head>")
    page = client[:head] + inject + client[head:]
    body = page.rindex("</body>")
    return page[:body] + extra_body + page[body:]


def read_viser(data: bytes) -> dict:
    """The metadata of a ``.viser`` file: ``durationSeconds``, ``messages`` ((time [s], message
    dict) in order), ``viserVersion`` (the format ``StateSerializer.serialize`` writes: an 8-byte
    size, then zstd of an 8-byte msgpack length, the msgpack and the binary buffers)."""
    import msgspec
    import zstandard

    size = int.from_bytes(data[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(data[8:], max_output_size=size)
    n = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8:8 + n])
