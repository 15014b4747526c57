"""MuJoCo's log (cc_viz.model.mjlog): its warnings never land in the working directory."""

import os
import subprocess
import sys

UNSTABLE = """
import mujoco, numpy as np
from cc_viz.model import mjlog
import cc_viz.model.scene  # importing the scene code routes the log
m = mujoco.MjModel.from_xml_string('<mujoco><worldbody><body><freejoint/><geom size="0.1"/></body></worldbody></mujoco>')
d = mujoco.MjData(m)
d.qpos[0] = np.nan
mujoco.mj_step(m, d)  # "Nan, Inf or huge value in QPOS": a warning MuJoCo logs
if len(sys.argv) > 1:
    mjlog.route(sys.argv[1])
    d = mujoco.MjData(m)  # MuJoCo logs a kind of warning once per MjData
    d.qpos[0] = np.nan
    mujoco.mj_step(m, d)
print(mjlog.logfile())
"""


def _run(cwd, *args):
    env = dict(os.environ, TMPDIR=str(cwd / "tmp"))
    (cwd / "tmp").mkdir(exist_ok=True)
    out = subprocess.run([sys.executable, "-c", "import sys\n" + UNSTABLE, *args], cwd=cwd, env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.strip()


def test_a_warning_goes_to_a_private_temporary_directory_not_the_working_directory(tmp_path):
    logfile = _run(tmp_path)
    assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
    assert logfile == str((tmp_path / "tmp" / f"cc_viz-{os.getuid()}" / "MUJOCO_LOG.TXT").resolve())
    assert "Nan, Inf or huge value in QPOS" in open(logfile).read()


def test_a_run_routes_it_into_its_own_directory(tmp_path):
    logfile = _run(tmp_path, str(tmp_path / "runs" / "h3"))
    assert logfile == str((tmp_path / "runs" / "h3" / "MUJOCO_LOG.TXT").resolve())
    assert "QPOS" in open(logfile).read() and not (tmp_path / "MUJOCO_LOG.TXT").exists()
