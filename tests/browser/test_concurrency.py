"""Clients steering one app at once for 15 s of simulated time: five threads posting conflicting
commands through the session methods the GUI callbacks call, and two real Chromium pages clicking and
typing. Every command is applied exactly once, in the order posted; the final state is consistent.
"""

import json
import logging
import random
import re
import threading
import time

import numpy as np
import pytest

from cc_viz.app.commands import Refused
from cc_viz.app.session import APPLIED_LOG_LEN
from cc_viz.belief import region
from cc_viz.control.policies import CONTROLLERS
import pages  # noqa: E402 - same directory (rootdir import)

SIM_S = 15.0          # simulated time to steer for
DEADLINE_S = 600.0    # a safety net only; the test takes ~1 min
VIEWPORT = {"width": 640, "height": 480}
# Each client's share of the applied log, so the log holds every command however long the 15 s of
# simulated time take (a slow machine simulates slower while the clients post as fast).
POSTS_PER_CLIENT = APPLIED_LOG_LEN // 10


class Client(threading.Thread):
    """Posts a random mix of valid, conflicting and invalid commands; remembers what it posted."""

    def __init__(self, i: int, session, stop: threading.Event):
        super().__init__(name=f"client-{i}", daemon=True)
        self.i, self.session, self.stop_event = i, session, stop
        self.posted: list[tuple[str, object]] = []   # (command kind, check of its argument)
        self.error: BaseException | None = None
        self.refused = 0

    def run(self) -> None:
        rng = random.Random(self.i)
        try:
            for k in range(10**9):
                if self.stop_event.is_set() or len(self.posted) + self.refused >= POSTS_PER_CLIENT:
                    return
                self._one(rng, k)
                time.sleep(rng.uniform(0.02, 0.08))
        except BaseException as e:  # noqa: BLE001 - reported by the test
            self.error = e

    def _post(self, kind, fn, *args, check=None, **kwargs) -> None:
        try:
            msg = fn(*args, **kwargs)
        except Refused:  # e.g. a run while another client's run is going: nothing posted
            self.refused += 1
            return
        if msg != "unchanged":
            self.posted.append((kind, check))

    def _one(self, rng: random.Random, k: int) -> None:
        s = self.session
        r = rng.random()
        if r < 0.25:
            conf = round(0.5 + 1e-5 * (10_000 * self.i + k), 6)   # unique to this client and command
            self._post("edit", s.set_confidence, conf, check=lambda t, c=conf: t.controller.confidence == c)
        elif r < 0.38:
            f = rng.choice([8.0, 10.0, 12.0, 15.0])
            self._post("edit", s.set_contact, "table", target_force_n=f,
                       check=lambda t, f=f: t.contact("table").target_force_n == f)
        elif r < 0.48:
            g = [0.45 + rng.uniform(-0.01, 0.01), rng.uniform(-0.01, 0.01), 0.03 + rng.uniform(-0.01, 0.01)]
            self._post("edit", s.set_contact, "table", guess_m=g,
                       check=lambda t, g=g: np.allclose(t.contact("table").guess_m, g, rtol=0, atol=1e-12))
        elif r < 0.60:
            self._post("run", s.run, rng.randint(1, 3))
        elif r < 0.64:
            self._post("pause", s.pause, True)
        elif r < 0.76:
            self._post("pause", s.pause, False)
        elif r < 0.78:
            self._post("step", s.step)
        elif r < 0.83:
            name = rng.choice(CONTROLLERS)
            self._post("controller", s.set_controller, name, check=lambda a, n=name: a == n)
        elif r < 0.85:
            self._post("reset_learning", s.reset_learning)
        elif r < 0.86:
            self._post("reset_robot", s.reset_robot)
        else:
            bad = rng.choice([lambda: s.set_confidence(float("nan")), lambda: s.set_confidence(1.5),
                              lambda: s.set_contact("table", target_force_n=-1.0),
                              lambda: s.set_contact("table", guess_m=[float("nan"), 0.0, 0.03]),
                              lambda: s.run(0), lambda: s.set_controller("magic"),
                              lambda: s.select_task("../../etc/passwd"), lambda: s.set_speed(3.0)])
            try:
                bad()
            except Refused:
                return
            raise AssertionError("an invalid value was accepted")


@pytest.fixture
def app(tmp_path):
    with pages.running_app("approach", out=tmp_path) as a:
        yield a


def _open(browser, app):
    page = browser.new_page(viewport=VIEWPORT)  # (conftest: waits pages.TIMEOUT_S)
    page.goto(pages.url(app.port))
    page.get_by_role("button", name="Run one trial").wait_for()
    # Refusals pile up as notifications over the small page; let clicks pass through them.
    page.add_style_tag(content=pages.NOTICES_TAKE_NO_CLICKS)
    return page


def test_five_clients_steering_at_once(browser, app, caplog):
    caplog.set_level(logging.WARNING)
    s = app.session
    pages = [_open(browser, app), _open(browser, app)]
    assert s.wait_until(lambda snap: len(app.server.get_clients()) == 2, 90)
    runner, typist = pages
    typist.get_by_role("tab", name="Task").click()
    slider = typist.locator('label:text-is("Confidence")').get_attribute("for")
    conf_box = typist.locator(f'[id="{slider}"]').locator("xpath=../..").locator("input:not([type=hidden])")
    pause_button = runner.get_by_role("button", name=re.compile(r"^(Pause|Resume)$"))

    stop = threading.Event()
    clients = [Client(i, s, stop) for i in range(5)]
    for c in clients:
        c.start()
    typed = set()
    t0 = time.monotonic()
    j = 0

    def from_pages():
        return [e for e in list(s.applied_log) if not e.origin.startswith("client-") and e.origin != "MainThread"]
    try:
        # At least two rounds, a pause and a run, each with typing: on a loaded machine one round
        # can take 15-30 s (the pages draw a trial run at full speed in software).
        # Go on until both pages' kinds have been applied too: a typed value can be refused (the
        # clients' conflicting commands) or still be on its way when SIM_S are simulated.
        while ((s.snapshot().sim_time_s < SIM_S or j < 2 or not {"edit", "pause"} <= {e.kind for e in from_pages()})
               and time.monotonic() - t0 < DEADLINE_S):
            if j % 2:
                runner.get_by_role("button", name="Run one trial").click()
            else:
                pause_button.click()
            j += 1
            value = f"{0.8 + 0.001 * (j % 190):.3f}"
            conf_box.fill(value)
            conf_box.press("Enter")
            typed.add(float(value))
    finally:
        stop.set()
        for c in clients:
            c.join(30)
    assert s.snapshot().sim_time_s >= SIM_S, f"the session did not get through {SIM_S} s of simulated time"
    for c in clients:
        assert c.error is None, f"{c.name}: {c.error!r}"
    s.pause(False)
    assert s.wait_idle(120)

    # Every command applied exactly once, in queue order, each client's in the order it posted them.
    log = list(s.applied_log)
    assert s.posted < APPLIED_LOG_LEN  # the log holds every command
    assert [e.seq for e in log] == list(range(1, s.posted + 1))
    for c in clients:
        mine = [e for e in log if e.origin == c.name]
        assert [e.kind for e in mine] == [kind for kind, _ in c.posted], c.name
        assert all(check is None or check(e.arg) for e, (_, check) in zip(mine, c.posted)), c.name
        assert len(c.posted) > 50 and c.refused > 0   # it really steered, and met conflicts
    paged = [e for e in log if not e.origin.startswith("client-") and e.origin != "MainThread"]
    assert {e.kind for e in paged} >= {"edit", "pause"}  # both pages' clicks and typing arrived
    page_confidences = {e.arg.controller.confidence for e in paged if e.kind == "edit"}
    assert page_confidences & typed

    # The final state is consistent with the last applied commands.
    snap = s.snapshot()
    last_conf = [e.arg for e in log if e.kind == "edit"][-1].controller.confidence
    lam = region.confidence_to_lambda(last_conf)
    assert snap.lam == pytest.approx(lam) and s.experiment.settings.lam == pytest.approx(lam)
    assert s.experiment.controller == [e.arg for e in log if e.kind == "controller"][-1]
    assert snap.pending == () and snap.trial is None
    for b in snap.beliefs.values():
        assert np.all(np.isfinite(b.mean)) and np.allclose(b.cov, b.cov.T)
        assert np.all(np.linalg.eigvalsh(b.cov) > 0)
    trials = s.experiment.trials
    # 15 s of simulated time, and a trial of approach takes 3 s (the clients' commands also stop
    # and restart runs): at least two finished trials is what the time allows for sure.
    assert len(trials) >= 2, len(trials)
    assert [r.index for r in snap.rows] == [t.index for t in trials] == list(range(1, len(trials) + 1))
    assert s.wait_until(lambda _: f"{lam:.3f}" in app.controls.lam.content
                        and f"| {len(trials)} |" in app.controls.results.content, 60)
    saved = json.loads((snap.save_dir / "state.json").read_text())
    assert [t["index"] for t in saved["trials"]] == [t.index for t in trials]
    assert [t["status"] for t in saved["trials"]] == [t.status for t in trials]

    # Nothing went wrong along the way.
    assert not [n for n in s.notices_since(0) if n.level == "error"]
    assert not [r for r in caplog.records if r.levelno >= logging.ERROR]
    for p in pages:
        p.close()
