"""``python app.py`` (the app) at start-up: resume checks before the server starts, host warning, Ctrl-C."""

import json
import os
import signal
import subprocess
import sys

import pytest

import app
from cc_viz.viz import app as app_mod, serve

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert app.main(["--headless", "--task", "approach", "--trials", "1", "--out", str(out)]) == 0
    return out


@pytest.mark.parametrize("damage, extra, message", [
    (lambda d: (d / "state.json").unlink(), [], "no state.json in it"),
    (lambda d: (d / "state.json").write_text('{"version": 1, "task": '), [], "cannot be read as JSON"),
    (lambda d: None, ["--task", "zigzag"], "the run is of task 'approach', not 'zigzag'"),
    (lambda d: None, ["--seed", "7"], "the run used seed"),
])
def test_a_bad_resume_directory_is_one_message_and_status_2_before_the_server_starts(
        tmp_path, saved, damage, extra, message, capsys, monkeypatch):
    d = tmp_path / "run"
    d.mkdir()
    for p in saved.iterdir():
        (d / p.name).write_bytes(p.read_bytes())
    damage(d)
    before = {p.name: p.read_bytes() for p in d.iterdir()}

    def no_server(*a, **k):
        raise AssertionError("the server was started")
    monkeypatch.setattr(app_mod.viser, "ViserServer", no_server)
    capsys.readouterr()
    assert app.main(["--resume", str(d), "--port", "0", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cc-viz: error:") and message in err[0]
    assert {p.name: p.read_bytes() for p in d.iterdir()} == before


def test_missing_resume_directory(tmp_path, capsys):
    assert app.main(["--resume", str(tmp_path / "nope"), "--port", "0"]) == 2
    assert "no such directory" in capsys.readouterr().err


@pytest.mark.parametrize("host, loopback", [("127.0.0.1", True), ("localhost", True), ("::1", True),
                                            ("0.0.0.0", False), ("192.168.1.5", False), ("example.org", False)])
def test_loopback_hosts(host, loopback):
    assert serve._is_loopback(host) is loopback


def _serve_then_signal(args, sig):
    """Start ``python app.py ARGS``, wait for its start-up lines, send sig; (returncode, stdout, stderr)."""
    proc = subprocess.Popen([sys.executable, "app.py", "--port", "0", "--low-poly", *args],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    try:
        lines = []
        for line in proc.stdout:  # the server is up once it says where it saves
            lines.append(line)
            if "saving after every trial" in line:
                break
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    return proc.returncode, "".join(lines) + out, err


def _default_sigint():
    # A child inherits an ignored SIGINT (e.g. pytest run as a background job by a
    # non-interactive shell); these tests are about what the app does with Ctrl-C.
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_a_non_loopback_host_warns_and_ctrl_c_stops_cleanly(tmp_path, saved):
    rc, text, err = _serve_then_signal(["--host", "0.0.0.0", "--resume", str(saved), "--out", str(tmp_path)],
                                       signal.SIGINT)
    assert rc == 0, err
    assert "open http://127.0.0.1:" in text and f"resumed 1 trial of 'approach' from {saved}" in text
    assert f"saving after every trial in {saved}" in text
    warnings = [ln for ln in err.splitlines() if "warning" in ln]
    assert len(warnings) == 1 and "listening on 0.0.0.0" in warnings[0] and "no authentication" in warnings[0]
    assert json.loads((saved / "state.json").read_text())["run"]["complete"]  # idle at Ctrl-C: nothing marked


def test_the_default_host_does_not_warn(tmp_path):
    rc, text, err = _serve_then_signal(["--task", "approach", "--out", str(tmp_path)], signal.SIGINT)
    assert rc == 0, err
    assert f"saving after every trial in {tmp_path / 'approach'}" in text
    assert "warning" not in err


def test_sigterm_stops_the_app_cleanly(tmp_path):
    rc, _, err = _serve_then_signal(["--task", "approach", "--out", str(tmp_path)], signal.SIGTERM)
    assert rc == 0, err  # not -15: the server and the simulation thread were stopped
