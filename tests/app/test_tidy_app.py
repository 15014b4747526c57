"""Issue 29's tidied page, without a browser: the results tables' cells, the trial axes' ticks, the
labels of the drag handles, and refusals that name the control and what it allows."""

from types import SimpleNamespace

from cc_viz.viz import plots
from cc_viz.viz.status_text import NBSP, NOT_BROKEN, impacts_markdown, results_markdown

from test_app import FakeClient, app, person_sets  # noqa: E402,F401 - same directory (app: its fixture)


def _row(i, detected=True, reflex=False, status="ok"):
    """A trial entry as the tables read it (``history.TrialEntry`` and its ``ContactEntry``)."""
    c = SimpleNamespace(name="table", detected=detected, impact_force_n=8.04 if detected else None,
                        target_force_n=8.0, approach_velocity_mps=0.0503, belief_std_m=(0.0021, 0.001, 0.002),
                        prediction_error_m=0.0031 if detected else None, rejected_detections=(), reflex=reflex,
                        detected_at_s=1.0 if detected else None, released_at_s=None, normal=(0.0, 0.0, 1.0))
    return SimpleNamespace(index=i, status=status, controller="framework", completion_time_s=3.0,
                           transition_time_s=0.5, tracking_error_m=0.0, peak_force_n=8.0, contacts=(c,))


def _cells(table: str) -> list[list[str]]:
    return [[c.strip() for c in line.strip("|").split("|")] for line in table.splitlines() if line.startswith("|")]


def test_the_results_tables_have_one_value_per_cell():
    rows = (_row(1), _row(2, detected=False, reflex=True, status="aborted: force limit 60.0 N exceeded"))
    text = results_markdown(SimpleNamespace(rows=rows, task=None, save_dir=None))
    trials = _cells(text.split("**Impacts**")[0])
    assert trials[0] == ["#", "status", "ctrl", f"time{NBSP}[s]", f"low{NBSP}gain{NBSP}[s]"]
    assert trials[2:] == [["1", "ok", "framework", "3.00", "0.50"], ["2", "aborted", "framework", "3.00", "0.50"]]
    impacts = impacts_markdown(rows)
    cells = _cells(impacts)
    assert cells[0] == ["#", "contact", "F", "F_d", "v", "σ", "err"]
    assert cells[2:] == [["1", "table", "8.0", "8", "0.050", "2.1", "3.1"],
                         ["2", "table", NOT_BROKEN, "8", "0.050", "2.1", NOT_BROKEN]]
    assert impacts.splitlines()[-1] == "trial 2, table: not detected, met early (reflex)"


def test_trial_axes_tick_whole_trials():
    assert plots.TRIAL_INCRS[0] == 1 and all(float(x).is_integer() for x in plots.TRIAL_INCRS)


def test_across_trials_charts_use_whole_trial_ticks(app):
    for chart in app.learning_plots.charts:
        assert chart.axes[0]["incrs"] == plots.TRIAL_INCRS       # one trial: tick 1, not 1, 1, 1.001
    assert all("incrs" not in c.axes[0] for c in app.trial_plots.charts)   # time axes: uPlot's own


def test_each_handle_has_a_label_naming_its_contact_or_geom(app):
    assert set(app.gizmo_labels) == {"guess table", "move table"}
    assert app.gizmo_labels["guess table"].name == "/guess/table/label"
    assert app.gizmo_labels["move table"].name == "/move/table/label"


def test_a_refused_edit_names_the_control_and_what_is_allowed(app):
    client = FakeClient()
    cc = app.controls.contacts["table"]
    before = app.session.accepted_task.contact("table").target_force_n
    person_sets(cc.force, 80.0, client)
    person_sets(cc.beta, 5.0, client)
    person_sets(app.controls.trials, 500, client)
    (force_title, force_body), (beta_title, beta_body), (trials_title, trials_body) = client.notifications
    assert force_title == "table: Target force [N] refused" and "[0.5, 50]" in force_body and "80" in force_body
    assert beta_title == "table: Beta [m/s/N] refused" and "[1e-05, 0.1]" in beta_body
    assert trials_title == "Trials refused" and "[1, 200]" in trials_body
    assert cc.force.value == before and app.controls.trials.value == 5
