"""Issue 30: over every attack an attacker tried, pushed through the upload button's own path
(:meth:`UploadPanel.receive`, what the button's callback runs on a worker thread with the file's
bytes), the running app's peak RSS stays within +100 MB of idle, and each attack is refused with a
message on the page that uploaded it (no "failed", no traceback)."""

import gc
import math
import pathlib
import resource

import pytest

from cc_viz.app import tasks as session_tasks
from cc_viz.batch import args as cli_args
from cc_viz.model import scene
from cc_viz.task import generate
from cc_viz.viz import app as app_mod

from uploads import attacks  # tests/uploads.py (tests/ is on sys.path: conftest)
from test_app import FakeClient  # noqa: E402 - same directory

ZIGZAG = (scene.SCENES_DIR / "zigzag.toml").read_text()
MINE = ZIGZAG.replace('name = "zigzag"', 'name = "my zigzag"').encode()
GEN = generate.generate(3)
MAX_GROWTH_KB = 100 * 1024   # the issue's +100 MB
STATUS = pathlib.Path("/proc/self/status")


def _kb(field: str) -> int:
    for line in STATUS.read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise AssertionError(f"{field} not in {STATUS}")


def _reset_peak() -> bool:
    """Reset VmHWM (the peak RSS) to the current RSS (Linux >= 4.0); False where that is not allowed."""
    try:
        pathlib.Path("/proc/self/clear_refs").write_text("5")
    except OSError:
        return False
    return True


class Page(FakeClient):
    def __init__(self, client_id: int):
        super().__init__()
        self.client_id = client_id


@pytest.mark.skipif(not STATUS.exists(), reason="needs Linux's /proc/self/status")
def test_every_attack_is_refused_and_the_apps_peak_rss_stays_within_100_mb_of_idle(tmp_path, monkeypatch):
    uploads_built = attacks(ZIGZAG, GEN.toml, GEN.mjcf)   # built before idle is measured: their bytes are the attacker's
    cwd_log = pathlib.Path("MUJOCO_LOG.TXT")
    cwd_log_before = cwd_log.stat().st_size if cwd_log.exists() else None  # (one left by another program counts not)
    app = app_mod.start(cli_args.Args(task="approach", port=0, low_poly=True, out=tmp_path / "runs"), speed=math.inf)
    try:
        receive = app.controls.upload.receive   # what the page's upload button calls with the file's bytes
        warm = Page(1)
        assert receive(warm, "mine.toml", MINE) == "upload: my zigzag"             # warm-up: parse, validate, compile
        assert receive(warm, "generated_3.toml", GEN.toml.encode()) is None         # held for its environment
        assert receive(warm, "generated_3.xml", GEN.mjcf.encode()) == "upload: generated_3"
        assert [t for t, _ in warm.notifications] == ["Task added", "Upload held", "Task added"]
        # 5. after the cap on uploaded tasks each refusal must take its directory away again
        monkeypatch.setattr(session_tasks, "MAX_UPLOADED_TASKS", 2)
        upload_dir = app.session.upload_dir
        kept = sorted(upload_dir.iterdir())
        assert len(kept) == 2

        gc.collect()
        idle_kb = _kb("VmRSS")
        exact_peak = _reset_peak()
        if not exact_peak:   # ru_maxrss never decreases: the peak so far counts as idle
            idle_kb = max(idle_kb, resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)

        page = Page(2)
        outcomes = {}
        for label, name, content in uploads_built + [(f"upload {i} past the cap", "mine.toml", MINE) for i in range(60)]:
            before = len(page.notifications)
            assert receive(page, name, content) is None, f"{label}: accepted"
            outcomes[label] = page.notifications[before:]
        peak_kb = _kb("VmHWM") if exact_peak else resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print(f"\nidle RSS {idle_kb / 1024:.1f} MB, peak over {len(outcomes)} refused uploads {peak_kb / 1024:.1f} MB "
              f"(+{(peak_kb - idle_kb) / 1024:.1f} MB; {'VmHWM reset at idle' if exact_peak else 'ru_maxrss'})")

        for label, notes in outcomes.items():
            assert notes, f"{label}: no notification"
            assert all(t.startswith("Upload refused: ") and b for t, b in notes), f"{label}: {notes}"
        assert "already offers 2 uploaded tasks" in outcomes["upload 59 past the cap"][0][1]
        assert sorted(upload_dir.iterdir()) == kept                   # no refused upload left a directory
        assert not (tmp_path / "MUJOCO_LOG.TXT").exists()
        assert (cwd_log.stat().st_size if cwd_log.exists() else None) == cwd_log_before  # nothing written to it
        assert peak_kb - idle_kb <= MAX_GROWTH_KB, f"peak RSS {peak_kb} kB is {(peak_kb - idle_kb) / 1024:.0f} MB over idle"
    finally:
        app.stop()
