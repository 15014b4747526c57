"""cc_viz.batch.sweep_plot: labels in mm and mm/s, one legend for all panels, an aligned table."""

import pytest

from cc_viz.batch import figures, sweep_plot
from cc_viz.batch.sweep import PLOT_METRICS
from cc_viz.batch.sweep_plot import quantity


@pytest.mark.parametrize("key, label, factor", [
    ("contact.*.std_m", "std, every contact [mm]", 1e3),
    ("contact.wall.approach_velocity_mps", "approach velocity, wall [mm/s]", 1e3),
    ("contact.all.beta", "beta, every contact", 1.0),
    ("controller.confidence", "confidence", 1.0),
    ("controller.transition_time_s", "transition time [s]", 1.0),
    ("noise.ft_force_n", "noise ft force [N]", 1.0),
    ("last.tracking_error_m", "tracking error [mm]", 1e3),
    ("last.force_error_abs_mean_n", "mean |F - F_d| [N]", 1.0),
    ("last.paper.task_time_s", "task time, the paper's way [s]", 1.0),
    ("first.completion_time_s", "first trial: completion time [s]", 1.0),
])
def test_keys_read_as_words_in_sensible_units(key, label, factor):
    assert quantity(key) == (label, factor)


def _result():
    points = []
    for std in (0.00125, 0.01):
        for beta in (0.002, 0.003):
            m = {k: {"n": 3, "mean": 0.004 if k.endswith("_m") else 5.0, "std": 0.001, "half_width": 0.0005}
                 for k in PLOT_METRICS}
            points.append({"point": {"contact.*.std_m": std, "contact.*.beta": beta}, "runs": 3, "failed": 0,
                           "metrics": m})
    return {"task": "approach", "controller": "framework", "trials": 2, "seeds": [0, 1, 2],
            "parameters": ["contact.*.std_m", "contact.*.beta"], "points": points}


def test_a_sweep_plot_has_one_legend_and_axes_in_mm(tmp_path, monkeypatch):
    seen = {}

    def keep(fig, path, formats, stamp):
        seen.update(fig=fig, formats=formats, stamp=stamp)
        return [path]

    monkeypatch.setattr(figures, "save", keep)
    sweep_plot.plot(_result(), "contact.*.std_m", tmp_path / "p.png", PLOT_METRICS, ("png", "svg"))
    fig = seen["fig"]
    assert len(fig.legends) == 1 and all(ax.get_legend() is None for ax in fig.axes)
    assert [t.get_text() for t in fig.legends[0].get_texts()] == ["beta, every contact = 0.002",
                                                                  "beta, every contact = 0.003"]
    assert fig.axes[-1].get_xlabel() == "std, every contact [mm]"
    x = fig.axes[0].lines[0].get_xdata()
    assert list(x) == pytest.approx([1.25, 10.0])  # mm, not 0.00125 m
    assert "[mm]" in fig.axes[2].get_ylabel()     # the tracking error
    assert seen["stamp"] == "task approach, seeds 0-2, framework controller" and seen["formats"] == ("png", "svg")
    figures.plt.close(fig)


def test_the_printed_table_lines_up():
    lines = sweep_plot.table(_result(), PLOT_METRICS).splitlines()
    head, rows = lines[1], lines[2:]
    assert len(rows) == 4 and len({len(r) for r in [head, *rows]}) == 1  # every row as wide as the header
    assert head.split("  ")[0].strip() == "std, every contact [mm]"
    assert rows[0].lstrip().startswith("1.25") and "4 +- 0.5" in rows[0]  # mm in the table too
    ends = {r.index(" +- ") for r in rows}  # the first metric's column: one place in every row
    assert len(ends) == 1
