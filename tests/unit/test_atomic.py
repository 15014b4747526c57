"""The one atomic write (cc_viz.util.atomic): unique temporary names, the file and its directory synced."""

import os
import threading

from cc_viz.util import atomic


def test_two_writers_of_one_file_never_collide_and_leave_no_temporary_file(tmp_path):
    path, errors = tmp_path / "state.json", []

    def writer(text):
        try:
            for _ in range(200):
                atomic.write_atomic(path, text)
        except Exception as e:  # noqa: BLE001 - collected: the test fails on any
            errors.append(e)

    threads = [threading.Thread(target=writer, args=(t * 1000,)) for t in ("a", "b")]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert path.read_text() in ("a" * 1000, "b" * 1000)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json"]


def test_the_file_and_its_directory_are_synced(tmp_path, monkeypatch):
    synced = []
    real = os.fsync
    monkeypatch.setattr(os, "fsync", lambda fd: (synced.append(os.path.isdir(f"/proc/self/fd/{fd}")), real(fd)))
    atomic.write_atomic(tmp_path / "x.csv", b"1,2\n")
    assert synced == [False, True]  # the file, then the directory holding it
    assert (tmp_path / "x.csv").read_bytes() == b"1,2\n"


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path, monkeypatch):
    path = tmp_path / "summary.json"
    path.write_text("old")
    monkeypatch.setattr(os, "replace", lambda a, b: (_ for _ in ()).throw(OSError("disk full")))
    try:
        atomic.write_atomic(path, "new")
    except OSError:
        pass
    assert path.read_text() == "old" and sorted(p.name for p in tmp_path.iterdir()) == ["summary.json"]
