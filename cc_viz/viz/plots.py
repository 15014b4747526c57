"""uPlot charts of the app, like the paper's Figure 7: the current trial and the trials so far.

Fed from :class:`cc_viz.app.session.Snapshot` data (plain numpy), never from the simulator. Series
are downsampled to at most :data:`MAX_POINTS` points. A chart stays hidden until it has data
(uPlot draws nothing sensible for zero points).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser
import viser.uplot as up

#: Most points a live series sends (uPlot draws ~2000 points x 4 series in well under a frame).
MAX_POINTS = 1500
GREY, BLUE, ORANGE, RED, GREEN = "#888888", "#2166c4", "#e08a00", "#c62828", "#2e7d32"
#: Tick steps of a trial-number axis: whole trials only (one trial is drawn over [1, 1.001], which
#: uPlot's own steps labelled 1, 1, 1.001, ...).
TRIAL_INCRS = (1, 2, 5, 10, 20, 50, 100, 200)


def downsample(k: int, max_points: int = MAX_POINTS) -> np.ndarray:
    """Indices of at most ``max_points`` samples of the first k, always including the last."""
    if k <= max_points:
        return np.arange(k)
    idx = np.linspace(0, k - 1, max_points).round().astype(int)
    return np.unique(idx)


def css(rgb) -> str:
    r, g, b = (int(c) for c in rgb)
    return f"rgb({r},{g},{b})"


def _chart(gui, title: str, x_label: str, series: Sequence[up.Series], y_label: str,
           y_range: tuple | None = None) -> viser.GuiUplotHandle:
    n = len(series) + 1
    scales = {"x": up.Scale(time=False, auto=True)}
    scales["y"] = up.Scale(auto=y_range is None, **({"range": y_range} if y_range else {}))
    return gui.add_uplot(
        data=tuple(np.zeros(2) for _ in range(n)), series=(up.Series(label=x_label), *series),
        title=title, scales=scales, legend=up.Legend(show=True),
        axes=(up.Axis(label=x_label, **({"incrs": TRIAL_INCRS} if x_label == "trial" else {})),
              up.Axis(label=y_label, size=50)), aspect=1.6, visible=False)


def _value(c, key: str) -> float:
    """One contact's (``history.ContactEntry``) value for a chart: nan when not measured; its belief
    std's largest axis for ``belief_std_max_m``."""
    v = max(c.belief_std_m) if key == "belief_std_max_m" else getattr(c, key)
    return float("nan") if v is None else v


def _finite(a: np.ndarray) -> np.ndarray:
    """uPlot cannot scale NaN: missing values (an undetected contact) are drawn at 0 instead."""
    return np.where(np.isfinite(a), a, 0.0)


class _Charts:
    """A hint shown until there is data, then the charts (``self.hint``, ``self.charts``)."""

    hint: viser.GuiMarkdownHandle
    charts: tuple

    def _show(self, data: bool) -> None:
        self.hint.visible = not data
        for c in self.charts:
            c.visible = data

    def remove(self) -> None:
        self.hint.remove()
        for c in self.charts:
            c.remove()


class TrialPlots(_Charts):
    """Path speed, acceleration, force and alpha over the current trial.

    Args:
        gui: ``server.gui`` (inside the container the charts belong in).
        target_forces: contact name -> target impact force [N] (one dashed line each).
    """

    def __init__(self, gui, target_forces: dict[str, float]):
        self.target_forces = dict(target_forces)
        self.speed = _chart(gui, "Path speed", "t [s]", (
            up.Series(label="original P", stroke=GREY, width=1.5, dash=(6, 4)),
            up.Series(label="retimed plan", stroke=ORANGE, width=1.5),
            up.Series(label="actual", stroke=BLUE, width=1.5)), "m/s")
        self.accel = _chart(gui, "Acceleration", "t [s]", (
            up.Series(label="|a| actual", stroke=BLUE, width=1.2),), "m/s²")
        self.force = _chart(gui, "End-effector force", "t [s]", (
            up.Series(label="|F|", stroke=RED, width=1.2),
            *(up.Series(label=f"F_d {n}", stroke=GREY, width=1, dash=(4, 4)) for n in self.target_forces)), "N")
        self.hint = gui.add_markdown("Run a trial to see its path speed, acceleration, force and α.")
        self.alpha = _chart(gui, "Controller activation α", "t [s]", (
            up.Series(label="α", stroke=GREEN, width=1.5),), "", y_range=(0.0, 1.05))
        self.charts = (self.speed, self.accel, self.force, self.alpha)
        self.points = 0  # points sent in the last update (for tests)

    def update(self, series: dict[str, np.ndarray], k: int, target_forces: dict[str, float] | None = None) -> None:
        """Draw the first k recorded steps of a trial's series; ``target_forces`` (contact -> [N]) are
        the targets that trial ran with (an edit since the charts were built changes them)."""
        if target_forces is not None:
            self.target_forces.update((n, v) for n, v in target_forces.items() if n in self.target_forces)
        if k < 2:
            return
        idx = downsample(k)
        t = series["t"][idx]
        self.speed.data = (t, series["v_nominal"][idx], series["v_plan"][idx], series["v"][idx])
        # The per-step acceleration is a 1 ms finite difference: average it over each plotted bin.
        a = series["a"][:k]
        edges = np.append(idx, k)
        a_bin = np.add.reduceat(a, idx) / np.maximum(np.diff(edges), 1)
        self.accel.data = (t, a_bin)
        f = np.linalg.norm(series["force"][idx], axis=1)
        self.force.data = (t, f, *(np.full(len(t), v) for v in self.target_forces.values()))
        self.alpha.data = (t, series["alpha"][idx])
        self.points = len(t)
        self._show(True)


class LearningPlots(_Charts):
    """Across trials: belief std and approach velocity per contact, impact force vs target,
    completion time. Fed with the snapshot's ``rows`` (``history.TrialEntry``)."""

    def __init__(self, gui, contacts: Sequence[str], colors: Sequence):
        self.contacts = list(contacts)
        cs = [css(c) for c in colors]
        per = lambda fmt, **kw: tuple(up.Series(label=fmt.format(n), stroke=c, width=2, **kw)  # noqa: E731
                                      for n, c in zip(self.contacts, cs))
        self.hint = gui.add_markdown("Finished trials show up here: belief std, approach velocity, impact "
                                     "force and completion time per trial.")
        self.time = _chart(gui, "Completion time", "trial", (up.Series(label="time", stroke=BLUE, width=2),), "s")
        self.std = self.velocity = self.impact = None
        if self.contacts:  # a task without expected contacts has only the completion time
            self.std = _chart(gui, "Belief std (largest axis)", "trial", per("{}"), "mm")
            self.velocity = _chart(gui, "Approach velocity", "trial", per("{}"), "m/s")
            self.impact = _chart(gui, "Impact force", "trial", (*per("{}"), *per("F_d {}", dash=(4, 4))), "N")
        self.charts = tuple(c for c in (self.std, self.velocity, self.impact, self.time) if c is not None)
        self.n = 0

    def update(self, rows) -> None:
        rows = list(rows)
        self.n = len(rows)
        if not rows:
            self._show(False)
            return
        x = np.array([r.index for r in rows], float)
        if len(x) == 1:  # uPlot needs two x values to draw a scale: repeat the one trial
            rows, x = rows * 2, np.array([x[0], x[0] + 1e-3])

        def col(key, scale=1.0):
            return [_finite(np.array([_value(r.contact(n), key) for r in rows], float) * scale) for n in self.contacts]

        if self.contacts:
            self.std.data = (x, *col("belief_std_max_m", 1e3))
            self.velocity.data = (x, *col("approach_velocity_mps"))
            self.impact.data = (x, *col("impact_force_n"), *col("target_force_n"))
        self.time.data = (x, np.array([r.completion_time_s for r in rows]))
        self._show(True)
