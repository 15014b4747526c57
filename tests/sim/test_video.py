"""``--video``: a headless run writes each trial as an mp4 (MuJoCo's offscreen renderer, PyAV), P and
the belief regions drawn; without OpenGL it is one error line naming what to install."""

import os
import pathlib
import subprocess
import sys

import numpy as np
import pytest

from cc_viz.batch import headless, replay
from cc_viz.batch.args import parse
from cc_viz.trial.series import load_trial
from cc_viz.viz import video

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _decode(path: pathlib.Path):
    import av

    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="rgb24") for f in container.decode(stream)]
        return frames, stream.codec_context.name, float(stream.average_rate)


def test_a_headless_run_with_video_writes_an_mp4_of_each_trial(tmp_path):
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "app.py", "--headless", "--task", "approach", "--trials", "1", "--video",
                           "--out", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    mp4 = out / "approach-trial-001.mp4"
    frames, codec, rate = _decode(mp4)
    t = load_trial(out / "trial_001.npz")["t"]
    assert len(frames) == len(replay.frame_steps(t, video.FPS))  # 25 frames per simulated second, the last step too
    assert frames[0].shape == (video.HEIGHT, video.WIDTH, 3) and codec == "h264" and rate == pytest.approx(25.0)
    assert np.abs(frames[-1].astype(int) - frames[0].astype(int)).mean() > 0.5  # the arm moved
    assert not list(out.glob(".*.part"))


def test_the_overlays_are_drawn(tmp_path):
    # The last frame with P, the ellipsoids and the trace against the same frame without them.
    from cc_viz.learning.experiment import Experiment
    from cc_viz.task.load import load_task

    ex = Experiment(load_task("approach"))
    planned = replay.beliefs_of(ex)
    rec = ex.run_trial()
    tape = replay.tape_of(ex, rec, 1, *planned)
    data = video.frames_of(tape, ex.scene)
    assert len(data["ell_pos"]) == 1 and data["path"].shape[1] == 3 and len(data["trace"]) > 10
    assert np.allclose(data["ell_pos"][0], planned[0]["table"].mean)
    inside = np.any(data["path_rgb"] != np.array((150, 150, 150)), axis=1)
    assert inside.any() and not inside.all()  # a part of P inside the region, in the contact's colour
    short = dict(tape.series)
    keep = slice(len(short["t"]) - 2, None)  # the last two steps: two frames
    tape2 = replay.Tape(**{**tape.__dict__, "series": {k: v[keep] for k, v in short.items()}})
    with_overlay = tmp_path / "a.mp4"
    video.write_video(tape2, ex.scene, with_overlay, width=320, height=240)
    bare = replay.Tape(**{**tape2.__dict__, "beliefs": {}, "detected": {},
                          "series": {**tape2.series, "p": np.full_like(tape2.series["p"], 50.0)}})  # trace off-screen
    without = tmp_path / "b.mp4"
    video.write_video(bare, ex.scene, without, width=320, height=240)
    a, b = _decode(with_overlay)[0][-1], _decode(without)[0][-1]
    assert a.shape == (240, 320, 3)
    assert (np.abs(a.astype(int) - b.astype(int)).sum(axis=2) > 30).mean() > 0.001  # 0.27 % here (a 2 cm std)


def test_without_opengl_video_is_one_error_line_naming_what_to_install(tmp_path, monkeypatch, capsys):
    def no_gl():
        raise video.VideoError("no OpenGL for MuJoCo's offscreen renderer: MUJOCO_GL=egl: ... (Debian: apt-get "
                               "install libegl1 libegl-mesa0 libgl1-mesa-dri libopengl0)")
    monkeypatch.setattr(video, "check", no_gl)
    out = tmp_path / "run"
    assert headless.main(parse(["--headless", "--task", "approach", "--video", "--out", str(out)])) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cc-viz: error: --video: no OpenGL") and "libegl1" in err[0]
    assert not out.exists()


def test_a_platform_that_does_not_work_is_named_with_its_error(monkeypatch):
    monkeypatch.setattr(video, "_backend", None)
    monkeypatch.setenv("MUJOCO_GL", "wgl")  # not a Linux platform: MuJoCo refuses it at import
    with pytest.raises(video.VideoError, match=r"no OpenGL for MuJoCo's offscreen renderer: MUJOCO_GL=wgl: "
                                               r"RuntimeError: invalid value for environment variable MUJOCO_GL"):
        video.gl_backend()


def test_video_applies_to_a_headless_run_of_trials_only(capsys):
    import app

    assert app.main(["--video", "--port", "0"]) == 2
    assert "--video writes the videos of a --headless run" in capsys.readouterr().err
    assert os.environ.get("MUJOCO_GL") in (None, "", "egl", "osmesa")  # nothing here set it for the process
