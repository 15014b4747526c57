"""Real-browser fixtures: Debian's Chromium driven by Playwright (never a downloaded browser).

Without Chromium these tests skip locally; with CC_VIZ_REQUIRE_BROWSER=1 (set by .ci/run) a
missing browser is a failure instead, so CI can never count a skipped browser test as passing.
"""

import os
import shutil

import pytest

CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _chromium_path() -> str | None:
    for name in ("chromium", "chromium-browser"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="session")
def browser():
    path = _chromium_path()
    if path is None:
        msg = "Chromium not found (apt-get install chromium)"
        if os.environ.get("CC_VIZ_REQUIRE_BROWSER") == "1":
            pytest.fail(msg + " and CC_VIZ_REQUIRE_BROWSER=1")
        pytest.skip(msg)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        b = p.chromium.launch(executable_path=path, args=CHROMIUM_ARGS)
        yield b
        b.close()
