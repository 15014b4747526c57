"""Real-browser fixtures: Debian's Chromium driven by Playwright (never a downloaded browser).

Without Chromium these tests skip locally; with CC_VIZ_REQUIRE_BROWSER=1 (set by .ci/run) a
missing browser is a failure instead, so CI can never count a skipped browser test as passing.
"""

import os
import pathlib
import shlex
import shutil
import subprocess

import pytest

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


class PatientBrowser:
    """The browser, each of whose new pages and contexts waits ``pages.TIMEOUT_S`` for a click, a
    wait or a page load: Playwright's 30 s default is too short beside CPU-bound work (a replay's
    click took longer than that with two CPU hogs running)."""

    def __init__(self, browser):
        self._browser = browser

    def _patient(self, target):
        from pages import TIMEOUT_S

        target.set_default_timeout(TIMEOUT_S * 1000)
        target.set_default_navigation_timeout(TIMEOUT_S * 1000)
        return target

    def new_page(self, **kwargs):
        return self._patient(self._browser.new_page(**kwargs))

    def new_context(self, **kwargs):
        return self._patient(self._browser.new_context(**kwargs))

    def __getattr__(self, name):
        return getattr(self._browser, name)


def pytest_collection_modifyitems(items):
    """Every browser test in one xdist group: they run one after another in one worker, while the
    other workers run the rest of the suite."""
    here = pathlib.Path(__file__).parent
    for item in items:
        if here in item.path.parents:
            item.add_marker(pytest.mark.xdist_group("browser"))


#: Chromium's browser and GPU processes raise their own priority (nice -8) when they may (as root,
#: on CI). Its GPU process draws WebGL in software (0.5 of a core on an idle page, over a core while
#: a trial is shown) and so came before the app under test and the other test worker. It runs below
#: the tests instead, unable to raise itself.
LOW_PRIORITY = ["nice", "-n", "5"]
NO_PRIORITY_RAISE = ["setpriv", "--inh-caps=-sys_nice", "--bounding-set=-sys_nice"]


def _low_priority_launcher(chromium: str, folder: pathlib.Path) -> str:
    """An executable that starts ``chromium`` at nice 5 without the right to raise its priority
    (at nice 5 alone where setpriv cannot drop that right)."""
    prefix = LOW_PRIORITY
    if shutil.which("setpriv"):
        probe = subprocess.run([*NO_PRIORITY_RAISE, "true"], capture_output=True, check=False)
        if probe.returncode == 0:
            prefix = NO_PRIORITY_RAISE + LOW_PRIORITY
    launcher = folder / "chromium"
    launcher.write_text(f'#!/bin/sh\nexec {shlex.join([*prefix, chromium])} "$@"\n')
    launcher.chmod(0o755)
    return str(launcher)


@pytest.fixture(scope="session")
def browser(tmp_path_factory):
    path = _chromium_path()
    if path is None:
        msg = "Chromium not found (apt-get install chromium)"
        if os.environ.get("CC_VIZ_REQUIRE_BROWSER") == "1":
            pytest.fail(msg + " and CC_VIZ_REQUIRE_BROWSER=1")
        pytest.skip(msg)
    from playwright.sync_api import sync_playwright

    launcher = _low_priority_launcher(path, tmp_path_factory.mktemp("chromium"))
    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=launcher, args=CHROMIUM_ARGS)
        yield PatientBrowser(b)
        b.close()
