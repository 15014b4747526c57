"""One run directory, one writer (cc_viz.learning.rundir.lock_dir, cc_viz.learning.autosave.claim_dir), and run
directory names that stay one plain component under --out."""

import os
import subprocess
import sys

import pytest

from cc_viz.learning import autosave, rundir


def test_a_locked_directory_refuses_a_second_writer_until_released(tmp_path):
    first = rundir.lock_dir(tmp_path / "approach")
    with pytest.raises(rundir.Busy) as info:
        rundir.lock_dir(tmp_path / "approach")
    assert str(info.value).splitlines() == [str(info.value)]  # one line
    assert str(tmp_path / "approach") in str(info.value) and "another cc-viz run" in str(info.value)
    first.release()
    rundir.lock_dir(tmp_path / "approach").release()


def test_another_process_holding_the_lock_is_seen(tmp_path):
    d = tmp_path / "zigzag"
    d.mkdir()
    holder = subprocess.Popen([sys.executable, "-c", (
        "import fcntl, os, sys; fd = os.open(sys.argv[1], os.O_RDWR | os.O_CREAT); fcntl.flock(fd, fcntl.LOCK_EX); "
        "print('held', flush=True); sys.stdin.read()"), str(d / rundir.LOCK_FILE)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(rundir.Busy):
            rundir.lock_dir(d)
        saved, lock = autosave.claim_dir(tmp_path, "zigzag")  # the app goes on to the next name
        assert saved == tmp_path / "zigzag-2"
        lock.release()
    finally:
        holder.stdin.close()
        holder.wait(10)
    rundir.lock_dir(d).release()  # the holder is gone: its lock with it


def test_two_apps_on_one_out_get_two_directories_and_a_saved_one_is_never_reused(tmp_path):
    a, lock_a = autosave.claim_dir(tmp_path, "approach")
    b, lock_b = autosave.claim_dir(tmp_path, "approach")
    assert (a, b) == (tmp_path / "approach", tmp_path / "approach-2")
    lock_a.release()
    (a / rundir.STATE_FILE).write_text("{}")
    c, lock_c = autosave.claim_dir(tmp_path, "approach")  # a's is free of writers but holds a run
    assert c == tmp_path / "approach-3"
    lock_b.release()
    lock_c.release()
    assert autosave.claim_dir(None, "approach") == (None, None)


@pytest.mark.parametrize("label, name", [
    ("../../../../x", "_.._.._.._x"), ("/abs/path", "_abs_path"), ("..", "task"), (".hidden", "hidden"),
    ("upload: my zigzag", "upload__my_zigzag"), ("a/b/../../x", "a_b_.._.._x"), ("ü" * 100, "_" * 64),
])
def test_a_run_directory_name_is_one_plain_component(label, name, tmp_path):
    assert rundir.dir_name(label) == name
    d, lock = autosave.claim_dir(tmp_path, label)
    assert d.parent == tmp_path and d.name == name and os.path.realpath(d).startswith(str(tmp_path))
    lock.release()


def test_a_headless_run_on_a_directory_another_run_writes_is_refused_with_one_line(tmp_path, capsys):
    from cc_viz.batch import headless

    held = rundir.lock_dir(tmp_path / "run")
    try:
        assert headless.run_trials(None, 3, tmp_path / "run") == headless.EXIT_BAD_INPUT  # before any trial
    finally:
        held.release()
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("cc-viz: error: ") and "another cc-viz run" in err[0]
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [rundir.LOCK_FILE]


def test_an_experiment_on_a_directory_another_run_writes_is_refused(tmp_path, capsys):
    from cc_viz.batch import headless

    held = rundir.lock_dir(tmp_path / "h1")
    try:
        assert headless.run_experiment("h1", tmp_path / "h1", None) == headless.EXIT_BAD_INPUT
    finally:
        held.release()
    assert "another cc-viz run" in capsys.readouterr().err
