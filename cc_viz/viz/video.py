"""A finished trial as an mp4: MuJoCo's offscreen renderer, with P and the belief ellipsoids drawn.

The trial is drawn from its :class:`cc_viz.batch.replay.Tape` as the recorded replay is
(:mod:`cc_viz.viz.record`), frame by frame at 25 frames per simulated second: the robot posed from
the recorded joint angles, each contact's belief region (ellipsoid scaled by lambda, the colour of
its contact) and mean, P (grey, the parts inside the regions in the contact's colour, p_c a dot),
the tool's trace coloured by phase and each true contact point from the moment it was met. The
extra geometry is MuJoCo's user geoms (``mjv_initGeom`` / ``mjv_connector`` into the scene's
``geoms``), encoded as H.264 by PyAV (FFmpeg's libraries, shipped in its wheel).

Rendering needs OpenGL without a display: EGL (Debian: ``libegl1 libegl-mesa0 libgl1-mesa-dri
libopengl0``), else OSMesa (``libosmesa6``). ``MUJOCO_GL`` is read when MuJoCo is imported, and a
process may pick its OpenGL platform once, so the frames are drawn and encoded in a child process
(:func:`write_video`) with the platform :func:`gl_backend` found: ``MUJOCO_GL=egl``, else
``osmesa`` (only the one the environment names, if it names one). That also keeps the GIL and the
GL state out of a server's process. Nothing here imports viser.
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tempfile

import numpy as np

from cc_viz.batch import replay
from cc_viz.batch.replay import Tape
from cc_viz.belief import region
from cc_viz.control.phases import PHASE_RGB
from cc_viz.viz.path_model import PathModel, contact_colors

#: The frame [px] (even, as H.264's 4:2:0 needs) and rate [frames per simulated second].
WIDTH, HEIGHT = 640, 480
FPS = replay.DEFAULT_FPS
#: The camera is the app's start-up one (``scene_view``), this much closer to what it looks at.
ZOOM = 0.7
#: OpenGL platforms tried, in order, when MUJOCO_GL does not name one, and what Debian needs for each.
BACKENDS = ("egl", "osmesa")
PACKAGES = {"egl": "libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0", "osmesa": "libosmesa6"}
_CHILD = "import sys; from cc_viz.viz import video; sys.exit(video._child(sys.argv[1], sys.argv[2]))"
_PATH_RGB = (150, 150, 150)
_PATH_EVERY = 3   # P is sampled every 10 ms (path_model.PATH_DT_S); a line piece per 3 samples
_TRACE_EVERY = 2  # the trace has a point every 10 ms (replay.TRACE_PERIOD_S); a piece per 2
_TRUE_POINT_RGB = (230, 0, 230)


class VideoError(RuntimeError):
    """No video could be written; the message says why (what to install, for OpenGL)."""


def file_name(task_name: str, index: int) -> str:
    """A trial's video is ``<task>-trial-007.mp4``, beside its replay files."""
    return replay.file_stem(task_name, index) + ".mp4"


def frames_of(tape: Tape, scene, fps: float = FPS) -> dict[str, np.ndarray]:
    """What the video draws, as arrays: per frame the joint angles and the time; the overlays once.

    Returns:
        ``q`` (F, 7) [rad], ``t`` (F,) [s], ``qpos_adr`` (7,), ``path`` (N, 3) [m] with ``path_rgb``
        (N, 3) uint8 (grey, or the colour of the region a point is in), ``p_c`` (K, 3), ``p_c_rgb``,
        ``ell_pos`` (C, 3), ``ell_size`` (C, 3) semi-axes [m], ``ell_mat`` (C, 9) rotations,
        ``ell_rgb`` (C, 3), ``trace`` (T, 3) [m] with ``trace_t`` [s] and ``trace_rgb`` (phase
        colours), ``hit`` (H, 3) true contact points with ``hit_t`` [s], and ``camera`` (the
        app's start-up view: position, look-at [m], vertical field of view [deg]).
    """
    from cc_viz.viz.scene_view import CAMERA_FOV_DEG, CAMERA_LOOK_AT, CAMERA_POSITION  # the app's start-up view

    tape.check()
    s = tape.series
    steps = replay.frame_steps(s["t"], fps)
    names = tape.task.contact_names
    colors = np.array(contact_colors(len(names)), dtype=np.uint8).reshape(-1, 3)
    out: dict[str, np.ndarray] = {
        "q": np.asarray(s["q"])[steps], "t": np.asarray(s["t"])[steps], "qpos_adr": np.asarray(scene.qpos_adr),
        "camera": np.array([*CAMERA_POSITION, *CAMERA_LOOK_AT, CAMERA_FOV_DEG]), "fps": np.array(float(fps)),
    }
    path, path_rgb, p_c, p_c_rgb = np.zeros((0, 3)), np.zeros((0, 3), np.uint8), [], []
    if all(n in tape.beliefs for n in names):
        model = PathModel(tape.task)
        masks, firsts = model.regions(tape.beliefs, tape.lam, names, tape.approach_velocity)
        path = model.points
        path_rgb = np.tile(np.array(_PATH_RGB, np.uint8), (len(path), 1))
        for mask, color, first in zip(masks, colors, firsts):
            path_rgb[mask] = color
            if first is not None:
                p_c.append(first)
                p_c_rgb.append(color)
    out.update(path=path, path_rgb=path_rgb, p_c=np.reshape(p_c, (-1, 3)), p_c_rgb=np.reshape(p_c_rgb, (-1, 3)))
    ell = [(tape.beliefs[n], c) for n, c in zip(names, colors) if n in tape.beliefs]
    shapes = [region.ellipsoid(b, tape.lam) for b, _ in ell]
    out.update(ell_pos=np.reshape([b.mean for b, _ in ell], (-1, 3)),
               ell_size=np.reshape([e.semi_axes for e in shapes], (-1, 3)),
               ell_mat=np.reshape([_quat_to_mat(e.quat_wxyz) for e in shapes], (-1, 9)),
               ell_rgb=np.reshape([c for _, c in ell], (-1, 3)))
    idx = replay.trace_steps(s["t"], len(s["t"]) - 1)
    phases = np.clip(np.asarray(s["phase"])[idx].astype(int), 0, len(PHASE_RGB) - 1)
    out.update(trace=np.asarray(s["p"])[idx], trace_t=np.asarray(s["t"])[idx],
               trace_rgb=np.array(PHASE_RGB, np.uint8)[phases])
    hits = list(tape.detected.values())
    out.update(hit=np.reshape([p for _, p in hits], (-1, 3)), hit_t=np.array([t for t, _ in hits], float))
    return out


def _quat_to_mat(wxyz) -> np.ndarray:
    import mujoco

    mat = np.zeros(9)
    mujoco.mju_quat2Mat(mat, np.asarray(wxyz, float))
    return mat


def write_video(tape: Tape, scene, path: os.PathLike | str, *, fps: float = FPS, width: int = WIDTH,
                height: int = HEIGHT, timeout_s: float = 600.0) -> pathlib.Path:
    """Write trial ``tape`` (run on the compiled ``scene``) as an H.264 mp4 at ``path``.

    Raises:
        ValueError: the trial cannot be replayed (no joint angles), or a bad size or rate.
        VideoError: no OpenGL platform works (:func:`gl_backend`: the message names the Debian
            packages to install), or rendering or encoding failed.
    """
    import mujoco

    if width % 2 or height % 2 or width < 16 or height < 16:
        raise ValueError(f"the video's size must be even and at least 16 px, got {width} x {height}")
    path = pathlib.Path(path)
    data = frames_of(tape, scene, fps)
    data["size"] = np.array([width, height])
    backend = gl_backend()
    with tempfile.TemporaryDirectory(prefix="cc_viz-video-") as tmp:
        mujoco.mj_saveModel(scene.model, str(pathlib.Path(tmp) / "scene.mjb"), None)  # as simulated, moves included
        np.savez(pathlib.Path(tmp) / "frames.npz", **data)
        part = path.with_name(f".{path.name}.part")
        try:
            done = subprocess.run([sys.executable, "-c", _CHILD, tmp, str(part)], env=_child_env(backend),
                                  capture_output=True, text=True, timeout=timeout_s, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            part.unlink(missing_ok=True)
            raise VideoError(f"rendering the video took longer than {timeout_s:.0f} s") from None
        if done.returncode != 0:
            part.unlink(missing_ok=True)
            raise VideoError(f"rendering or encoding the video failed (MUJOCO_GL={backend}): {_last_line(done.stderr)}")
        os.replace(part, path)
    return path


def _last_line(text: str) -> str:
    return (text.strip().splitlines() or ["(no message)"])[-1]


def _child_env(backend: str) -> dict[str, str]:
    root = str(pathlib.Path(__file__).resolve().parents[2])  # the directory holding this cc_viz
    return dict(os.environ, MUJOCO_GL=backend,
                PYTHONPATH=os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p))


_PROBE = ("import sys, mujoco\n"
          "try:\n    mujoco.Renderer(mujoco.MjModel.from_xml_string('<mujoco/>'), 16, 16).close()\n"
          "except Exception as e:\n    print(type(e).__name__ + ': ' + str(e).replace('\\n', ' '), file=sys.stderr)\n"
          "    sys.exit(1)\n")
_backend: str | None = None


def check() -> str:
    """Raise :class:`VideoError` (saying what to install) unless a video can be written here: PyAV
    installed and an OpenGL platform that works (:func:`gl_backend`, returned)."""
    import importlib.util

    if importlib.util.find_spec("av") is None:
        raise VideoError("the mp4 encoder PyAV is not installed (pip install 'cc-viz[video]', or in a checkout "
                         "python -m pip install -e '.[video]')")
    return gl_backend()


def gl_backend() -> str:
    """The OpenGL platform MuJoCo's offscreen renderer works with here (``MUJOCO_GL`` if it names
    one, else the first of :data:`BACKENDS`), each tried in a child process; found once a process.

    Raises:
        VideoError: none works; the message gives each one's error and the Debian packages it needs.
    """
    global _backend
    if _backend is not None:
        return _backend
    wanted = os.environ.get("MUJOCO_GL", "").strip().lower()
    errors = []
    for backend in (wanted,) if wanted else BACKENDS:
        try:
            done = subprocess.run([sys.executable, "-c", _PROBE], env=_child_env(backend), capture_output=True,
                                  text=True, timeout=120, stdin=subprocess.DEVNULL)
        except subprocess.TimeoutExpired:
            errors.append(f"MUJOCO_GL={backend}: no context within 120 s")
            continue
        if done.returncode == 0:
            _backend = backend
            return backend
        hint = f" (Debian: apt-get install {PACKAGES[backend]})" if backend in PACKAGES else ""
        errors.append(f"MUJOCO_GL={backend}: {_last_line(done.stderr)}{hint}")
    raise VideoError("no OpenGL for MuJoCo's offscreen renderer: " + "; ".join(errors))


def _camera(cam_values: np.ndarray):
    """A free MjvCamera at the given position looking at the look-at point."""
    import mujoco

    pos, look = np.asarray(cam_values[:3]), np.asarray(cam_values[3:6])
    fwd = look - pos
    dist = float(np.linalg.norm(fwd))
    fwd /= dist
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = look
    cam.distance = dist * ZOOM
    cam.azimuth = float(np.degrees(np.arctan2(fwd[1], fwd[0])))
    cam.elevation = float(np.degrees(np.arcsin(fwd[2])))
    return cam


def _add(scene, kind, size, pos, mat, rgba) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    mujoco.mjv_initGeom(scene.geoms[scene.ngeom], kind, np.asarray(size, float), np.asarray(pos, float),
                        np.asarray(mat, float), np.asarray(rgba, np.float32))
    scene.ngeom += 1


def _line(scene, a, b, rgba, width_px: float) -> None:
    import mujoco

    if scene.ngeom >= scene.maxgeom:
        return
    g = scene.geoms[scene.ngeom]
    mujoco.mjv_initGeom(g, mujoco.mjtGeom.mjGEOM_LINE, np.zeros(3), np.zeros(3), np.eye(3).ravel(),
                        np.asarray(rgba, np.float32))
    mujoco.mjv_connector(g, mujoco.mjtGeom.mjGEOM_LINE, width_px, np.asarray(a, float), np.asarray(b, float))
    scene.ngeom += 1


def _rgba(rgb, alpha: float = 1.0) -> np.ndarray:
    return np.append(np.asarray(rgb, float) / 255.0, alpha)


def _overlay(scene, d: dict, t: float) -> None:
    """P, the regions, p_c, the ellipsoids and means, the trace up to ``t`` and the contacts met."""
    import mujoco

    eye = np.eye(3).ravel()
    g = mujoco.mjtGeom
    path, rgb = d["path"], d["path_rgb"]
    for i in range(0, len(path) - 1, _PATH_EVERY):  # a piece every 30 ms of P: smooth, and few geoms
        j = min(i + _PATH_EVERY, len(path) - 1)
        inside = bool(np.any(rgb[i] != _PATH_RGB))
        _line(scene, path[i], path[j], _rgba(rgb[i]), 6.0 if inside else 3.0)
    for p, c in zip(d["p_c"], d["p_c_rgb"]):
        _add(scene, g.mjGEOM_SPHERE, (0.009, 0, 0), p, eye, _rgba(c))
    for pos, size, mat, c in zip(d["ell_pos"], d["ell_size"], d["ell_mat"], d["ell_rgb"]):
        _add(scene, g.mjGEOM_ELLIPSOID, size, pos, mat, _rgba(c, 0.3))
        _add(scene, g.mjGEOM_SPHERE, (0.006, 0, 0), pos, eye, _rgba(c))
    trace, tt, trgb = d["trace"], d["trace_t"], d["trace_rgb"]
    k = int(np.searchsorted(tt, t, side="right"))
    for i in range(_TRACE_EVERY, k + _TRACE_EVERY - 1, _TRACE_EVERY):  # the trace up to t, every 20 ms
        j = min(i, k - 1)
        _line(scene, trace[i - _TRACE_EVERY], trace[j], _rgba(trgb[j]), 4.0)
    for p, th in zip(d["hit"], d["hit_t"]):
        if t >= th:
            _add(scene, g.mjGEOM_SPHERE, (0.008, 0, 0), p, eye, _rgba(_TRUE_POINT_RGB))


def _child(tmp: str, out: str) -> int:
    """In the child process (MUJOCO_GL set): draw every frame and encode them; exit status 0."""
    import mujoco

    d = dict(np.load(pathlib.Path(tmp) / "frames.npz"))
    model = mujoco.MjModel.from_binary_path(str(pathlib.Path(tmp) / "scene.mjb"))
    width, height = (int(v) for v in d["size"])
    model.vis.global_.offwidth, model.vis.global_.offheight = max(width, 640), max(height, 480)
    model.vis.global_.fovy = float(d["camera"][6])
    model.vis.headlight.ambient[:] = 0.45  # brighter than MuJoCo's default (the scenes have no lights of their own)
    model.vis.headlight.diffuse[:] = 0.55
    renderer = mujoco.Renderer(model, height=height, width=width)
    import av

    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0  # a third less time a frame in software GL
    renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    data = mujoco.MjData(model)
    cam = _camera(d["camera"])
    qadr = d["qpos_adr"].astype(int)
    fps = float(d["fps"])
    with av.open(out, mode="w", format="mp4") as container:
        stream = container.add_stream("libx264", rate=int(round(fps)))
        stream.width, stream.height, stream.pix_fmt = width, height, "yuv420p"
        stream.options = {"crf": "23", "preset": "veryfast"}
        for q, t in zip(d["q"], d["t"]):
            data.qpos[qadr] = q
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera=cam)
            _overlay(renderer.scene, d, float(t))
            frame = av.VideoFrame.from_ndarray(renderer.render(), format="rgb24")
            container.mux(stream.encode(frame))
        container.mux(stream.encode())
    renderer.close()
    return 0
