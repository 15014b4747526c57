"""Issue 29's tidied page, measured in Chromium: inputs wide enough for their values, the Results
tables (one value per cell, headers on one line, nothing clipped), a label on each drag handle, and
a refused edit notified with the control's name and what is allowed.

One app (three_contacts, low-poly meshes) and one page for the module; every wait is on a state
(a DOM condition, the session's snapshot), with generous timeouts for a loaded machine."""


import numpy as np
import pytest


from pages import TIMEOUT_S, open_page, project  # noqa: E402 - same directory (rootdir import)
from test_record_browser import _settled  # noqa: E402
from test_render import changed  # noqa: E402
import pages  # noqa: E402 - same directory (rootdir import)

MS = TIMEOUT_S * 1000
VIEWPORT = {"width": 1280, "height": 800}

#: Every visible text input of the right panel: its value, its inner width and its content's.
INPUTS_JS = """() => Array.from(document.querySelectorAll('input')).filter(e => e.offsetParent !== null
    && e.type !== 'hidden' && e.getBoundingClientRect().left > window.innerWidth / 2)
    .map(e => ({value: e.value, client: e.clientWidth, scroll: e.scrollWidth}))"""
#: Each table of the Results tab (not the charts' legends, on the left): its cells' text, each header's height over its line height, the
#: table's and its container's widths.
TABLES_JS = """() => Array.from(document.querySelectorAll('table')).filter(t => t.offsetParent !== null
    && !t.classList.contains('u-legend') && t.getBoundingClientRect().left > window.innerWidth / 2).map(t => {
    const box = t.parentElement;
    return {
      head: Array.from(t.querySelectorAll('th')).map(h => h.innerText),
      lines: Array.from(t.querySelectorAll('th')).map(h => {
          const r = document.createRange(); r.selectNodeContents(h); return r.getClientRects().length; }),
      cells: Array.from(t.querySelectorAll('tbody tr')).map(r => Array.from(r.querySelectorAll('td')).map(c => c.innerText)),
      clipped: Array.from(t.querySelectorAll('th, td')).filter(c => c.scrollWidth > c.clientWidth + 1).length,
      table: t.getBoundingClientRect().right, right: box.getBoundingClientRect().right,
      scroll: box.scrollWidth, client: box.clientWidth};
  })"""


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    with pages.running_app("three_contacts", out=tmp_path_factory.mktemp("runs")) as a:
        yield a


@pytest.fixture(scope="module")
def page(browser, app):
    pg = open_page(browser, app, viewport=VIEWPORT, close_notices=True)
    yield pg
    pg.close()


def _number_box(page, label: str, nth: int = 0):
    field = page.locator(f'label:text-is("{label}")').nth(nth).get_attribute("for")
    return page.locator(f'[id="{field}"]')


def test_inputs_are_wide_enough_for_their_values(page, app):
    s = app.session
    table, wall = s.accepted_task.contact("table"), s.accepted_task.contact("wall")
    s.set_contact("table", std_m=(0.115, 0.115, 0.115))          # the value, on each axis
    s.set_contact("wall", guess_m=(0.445, 0.265, 0.115))
    assert s.wait_until(lambda snap: snap.task.contact("table").std_m[0] == 0.115, TIMEOUT_S)
    page.get_by_role("tab", name="Task").click()
    page.wait_for_function("() => Array.from(document.querySelectorAll('input')).some(e => e.value === '0.115')",
                           timeout=MS)
    inputs = page.evaluate(INPUTS_JS)
    shown = [i for i in inputs if i["value"] == "0.115"]
    assert len(shown) >= 4                                    # three std axes and the wall's z
    cut = [i for i in inputs if i["scroll"] > i["client"]]
    assert not cut, f"values cut off: {cut}"
    assert min(i["client"] for i in shown) >= 60              # 50 px before: 0.115 showed as 0.11
    s.set_contact("table", std_m=table.std_m if table.std_m is not None else np.sqrt(np.diag(table.cov_m2)))
    s.set_contact("wall", guess_m=wall.guess_m)                 # the task as it was, for the next tests


def test_the_results_tables_have_one_value_per_cell_headers_on_one_line_and_nothing_clipped(page, app):
    s = app.session
    if not s.snapshot().rows:
        s.run(1)
    assert s.wait_idle(TIMEOUT_S * 4) and s.wait_until(lambda snap: len(snap.rows) >= 1, TIMEOUT_S)
    page.get_by_role("tab", name="Results").click()
    page.get_by_text("Impacts").first.wait_for(timeout=MS)
    page.wait_for_function("() => document.querySelectorAll('table').length >= 3", timeout=MS)
    tables = page.evaluate(TABLES_JS)
    heads = [t["head"] for t in tables]
    assert heads[:2] == [["#", "status", "ctrl", "time\u00a0[s]", "low\u00a0gain\u00a0[s]"],
                         ["#", "contact", "F", "F_d", "v", "σ", "err"]]
    for t in tables:
        assert all(n == 1 for n in t["lines"]), f"a header wraps: {t['head']} {t['lines']}"
        assert t["clipped"] == 0 and t["scroll"] <= t["client"] and t["table"] <= t["right"] + 1, t
    impacts = tables[1]["cells"]
    assert len(impacts) == 3 and {r[1] for r in impacts} == {"table", "wall", "obstacle"}
    for row in tables[0]["cells"] + impacts:                  # one number (or word) a cell
        assert all("," not in c and "/" not in c and len(c.split()) == 1 for c in row), row
    row = s.snapshot().rows[-1]
    c = row.contacts[0]
    assert impacts[0][2] == f"{c.impact_force_n:.1f}" and impacts[0][3] == f"{c.target_force_n:g}"


def test_each_drag_handle_is_labelled_with_its_contact_or_geom(page, app):
    names = app.session.snapshot().task.contact_names
    assert set(app.gizmo_labels) == {f"guess {n}" for n in names} | {f"move {g}" for g in ("table", "wall", "obstacle")}
    for text, label in app.gizmo_labels.items():
        kind, name = text.split()
        gizmo = (app.gizmos if kind == "guess" else app.env_gizmos)[name]
        assert label.text == text and label.name.startswith(gizmo.name + "/")   # moves with its handle
    page.get_by_role("tab", name="Run").click()
    camera = next(iter(app.server.get_clients().values())).camera
    box = page.locator("canvas").first.bounding_box()
    shown = _settled(page)
    for label in app.gizmo_labels.values():
        label.visible = False
    hidden = _settled(page)
    for label in app.gizmo_labels.values():
        label.visible = True
    diff = changed(shown, hidden)
    where = [(text, project(camera, box, _world(app, text))) for text in app.gizmo_labels]
    on_page = [(t, u - box["x"], v - box["y"]) for t, (u, v) in where
               if 0 <= u - box["x"] < box["width"] and 0 <= v - box["y"] < box["height"]]
    assert len(on_page) >= 4
    for text, u, v in on_page:        # each label drawn just above its handle's z arrow
        patch = diff[max(0, int(v) - 60):int(v) + 10, max(0, int(u) - 60):int(u) + 60]
        assert patch.sum() > 30, f"label {text!r} not drawn near ({u:.0f}, {v:.0f})"


def _world(app, text: str) -> np.ndarray:
    kind, name = text.split()
    gizmo = (app.gizmos if kind == "guess" else app.env_gizmos)[name]
    return np.asarray(gizmo.position) + app.gizmo_labels[text].position


def test_a_refused_target_force_is_notified_naming_the_control_and_what_is_allowed(page, app):
    page.get_by_role("tab", name="Task").click()
    box = _number_box(page, "Target force [N]")
    before = app.session.accepted_task.contact("table").target_force_n
    box.fill("80")
    box.press("Enter")
    note = page.locator(".mantine-Notification-root", has_text="table: Target force [N] refused")
    note.first.wait_for(timeout=MS)
    text = note.first.inner_text()
    assert "[0.5, 50]" in text and "80" in text and "accepted value again" in text
    page.wait_for_function(f"(id) => document.getElementById(id).value === '{before:g}'",
                           arg=box.get_attribute("id"), timeout=MS)
    assert app.session.accepted_task.contact("table").target_force_n == before
