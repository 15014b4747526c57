"""The API reference (docs/build_api.py, pdoc) builds from the docstrings with every warning an error."""

import pathlib
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "docs"))
import build_api  # noqa: E402


def test_the_api_reference_builds_without_a_warning(tmp_path):
    out = tmp_path / "api"
    done = subprocess.run([sys.executable, str(ROOT / "docs" / "build_api.py"), str(out)], capture_output=True,
                          text=True, timeout=600, cwd=tmp_path)
    assert done.returncode == 0, done.stderr[-4000:]
    pages = {p.relative_to(out).as_posix() for p in out.rglob("*.html")}
    for page in ("index.html", "cc_viz.html", "cc_viz/learning/experiment.html", "cc_viz/trial/series.html",
                 "cc_viz/batch/warmup.html", "cc_viz/viz/video.html"):
        assert page in pages, f"{page} missing from the reference"
    experiment = (out / "cc_viz" / "learning" / "experiment.html").read_text()
    assert "run_trial" in experiment and "summary" in experiment  # the docstrings are in it


def test_only_pdocs_namedtuple_bug_on_a_real_namedtuple_is_let_through():
    msg = "Error parsing type annotation ForwardRef('np.ndarray') for {}.__init__. Import of np failed"
    assert build_api.problems([msg.format("cc_viz.belief.region.Ellipsoid")]) == []  # a NamedTuple
    for name in ("cc_viz.task.schema.Segment", "cc_viz.nope.Thing"):  # a dataclass; no such module
        assert build_api.problems([msg.format(name)]) == [msg.format(name)]
    assert build_api.problems(["cc_viz.x: Unknown docstring section"]) == ["cc_viz.x: Unknown docstring section"]
