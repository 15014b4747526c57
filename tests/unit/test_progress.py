"""cc_viz.batch.progress: plain lines with elapsed time and ETA off a terminal, a tqdm bar on one."""

import io

from cc_viz.batch import progress
from cc_viz.batch.progress import Progress


class _Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self):
        return self.t


class _Tty(io.StringIO):
    def isatty(self):
        return True


def test_off_a_terminal_each_item_is_one_line_with_elapsed_and_eta(monkeypatch):
    clock = _Clock()
    monkeypatch.setattr(progress.time, "monotonic", clock)
    out = io.StringIO()
    p = Progress(5, "trials", initial=1, file=out)  # a resumed run: 1 of 5 done before
    clock.t += 10.0
    p.done("trial 2: ok")
    clock.t += 20.0
    p.done("trial 3: ok")
    p.close()
    assert out.getvalue().splitlines() == [
        "[2/5] trial 2: ok (elapsed 00:10, eta 00:30)",  # 10 s an item here, 3 to go
        "[3/5] trial 3: ok (elapsed 00:30, eta 00:30)",  # 15 s an item, 2 to go
    ]
    assert "\r" not in out.getvalue()


def test_on_a_terminal_it_is_one_bar_redrawn_in_place():
    out = _Tty()
    with Progress(3, "runs", file=out) as p:
        for i in range(3):
            p.done(f"run {i}")
        p.write("a warning")
    text = out.getvalue()
    assert "\r" in text and "runs: 100%" in text and "3/3" in text and "run 2" in text
    assert "a warning\n" in text
