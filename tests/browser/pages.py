"""Opening the app in a Chromium page, as every browser test does (not a test module)."""

TIMEOUT_S = 90.0


def open_page(browser, app, *, clients: int = 1, viewport=None, close_notices: bool = False, **page_args):
    """A page on ``app``, its GUI drawn and the session seeing ``clients`` pages; with
    ``close_notices`` the software-WebGL notice is closed (it would cover the controls)."""
    pg = browser.new_page(viewport=viewport or {"width": 1280, "height": 720}, **page_args)
    pg.goto(f"http://127.0.0.1:{app.port}")
    pg.get_by_role("button", name="Run one trial").wait_for(timeout=TIMEOUT_S * 1000)
    assert app.session.wait_until(lambda s: len(app.server.get_clients()) == clients, TIMEOUT_S)
    if close_notices:
        for close in pg.locator(".mantine-Notification-root button").all():
            close.click()
    return pg
