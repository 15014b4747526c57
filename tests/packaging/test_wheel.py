"""The package as a user gets it: a wheel installed into a fresh virtual environment, outside the
checkout, started as ``cc-viz`` and ``python -m cc_viz`` from another directory.

Offline: the wheel is built with the running interpreter's setuptools (no build isolation) and
installed without dependencies into a venv that sees this interpreter's packages (numpy, MuJoCo,
Pinocchio, ...). About 25 s, most of it one headless trial.
"""

import json
import os
import pathlib
import shutil
import subprocess
import sys
import zipfile

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _run(cmd, cwd, env=None, timeout=300):
    r = subprocess.run(cmd, cwd=cwd, env=env, capture_output=True, text=True, timeout=timeout)
    assert r.returncode == 0, f"{cmd} -> {r.returncode}\nstdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
    return r


def test_wheel_installs_and_runs_headless(tmp_path):
    # Build from a copy: setuptools writes build/ and *.egg-info next to the sources.
    src = tmp_path / "src"
    shutil.copytree(ROOT / "cc_viz", src / "cc_viz", ignore=shutil.ignore_patterns("__pycache__"))
    for f in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / f, src / f)
    dist = tmp_path / "dist"
    _run([sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "--no-index",
          "--wheel-dir", str(dist), str(src)], cwd=tmp_path)
    (wheel,) = dist.glob("cc_viz-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for f in ("cc_viz/scenes/three_contacts.toml", "cc_viz/scenes/table_wall_obstacle.xml", "cc_viz/__main__.py",
              "cc_viz/model_data/panda/urdf/panda.urdf", "cc_viz/model_data/panda/LICENSE",
              "cc_viz/model_data/panda/meshes/collision/link4.stl", "cc_viz/model_data/panda/meshes/visual/hand.dae"):
        assert f in names
    # the Panda's whole description ships (no example-robot-data needed), and only it: ~11 MB
    assert sum(1 for n in names if n.startswith("cc_viz/model_data/panda/meshes/")) == 19
    assert 8e6 < sum(i.file_size for i in zipfile.ZipFile(wheel).infolist()) < 13e6

    venv = tmp_path / "venv"
    _run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], cwd=tmp_path)
    py, script = venv / "bin" / "python", venv / "bin" / "cc-viz"
    # --force-reinstall: this interpreter may hold an editable cc-viz of the same version.
    _run([str(py), "-m", "pip", "install", "--no-deps", "--no-index", "--force-reinstall", str(wheel)], cwd=tmp_path)

    work = tmp_path / "elsewhere"
    work.mkdir()
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    where = _run([str(py), "-c", "import cc_viz; print(cc_viz.__file__)"], cwd=work, env=env).stdout.strip()
    assert pathlib.Path(where).is_relative_to(venv), f"imported {where}, not the installed wheel"

    _run([str(script), "--headless", "--task", "three_contacts", "--trials", "1", "--out", "run"], cwd=work, env=env)
    summary = json.loads((work / "run" / "summary.json").read_text())
    assert [t["status"] for t in summary["trials"]] == ["ok"]

    help_text = _run([str(py), "-m", "cc_viz", "--help"], cwd=work, env=env).stdout
    assert "--headless" in help_text
