"""A sweep's result read by people: axis labels in sensible units, the plot per swept key, the table.

Keys and metrics are in SI (``contact.*.std_m``, ``last.tracking_error_m``); shown, lengths are
mm and speeds mm/s, and names read as words ("std, every contact [mm]").
"""

from __future__ import annotations

import pathlib

import numpy as np

#: SI suffix of a key -> (unit shown, factor from SI to it).
UNITS = {"_mps": ("mm/s", 1e3), "_m": ("mm", 1e3), "_n": ("N", 1.0), "_s": ("s", 1.0), "_rad": ("rad", 1.0)}
#: Metrics whose name alone does not say it well.
NAMES = {"paper.task_time_s": "task time, the paper's way", "force_error_abs_mean_n": "mean |F - F_d|",
         "prediction_error_max_m": "largest prediction error"}


def quantity(key: str) -> tuple[str, float]:
    """(label with unit, factor from the key's SI value) of a swept key or a metric.

    >>> quantity("contact.*.std_m")
    ('std, every contact [mm]', 1000.0)
    """
    bare = key.removeprefix("last.").removeprefix("first.")
    when = "first trial: " if key.startswith("first.") else ""
    parts = bare.split(".")
    where = ""
    if parts[0] == "contact" and len(parts) == 3:
        where = ", every contact" if parts[1] in ("*", "all") else f", {parts[1]}"
        bare = parts[2]
    elif parts[0] in ("controller", "noise") and len(parts) == 2:
        bare = parts[1] if parts[0] == "controller" else f"noise {parts[1]}"
    name = NAMES.get(bare)
    unit, factor = "", 1.0
    for suffix, (u, f) in UNITS.items():
        if bare.endswith(suffix):
            unit, factor = u, f
            name = name or bare[: -len(suffix)].replace("_", " ")
            break
    name = name or bare.replace("_", " ")
    return f"{when}{name}{where}" + (f" [{unit}]" if unit else ""), factor


def plot(result: dict, key: str, path: pathlib.Path, metrics: tuple[str, ...],
         formats: tuple[str, ...] = ("png",)) -> list[pathlib.Path]:
    """``metrics`` of the last trial against one swept key (mean, 95 % CI bars), a line per value
    of the other keys, with one legend for all panels."""
    from cc_viz.batch import figures  # matplotlib, only when a plot is drawn

    plt = figures.plt
    others = [k for k in result["parameters"] if k != key]
    groups: dict[tuple, list] = {}
    for p in result["points"]:
        groups.setdefault(tuple(p["point"][k] for k in others), []).append(p)
    xlabel, xf = quantity(key)
    fig, axes = plt.subplots(len(metrics), 1, figsize=(6.5, 2.1 * len(metrics) + 0.9), sharex=True)
    axes = np.atleast_1d(axes)
    for ax, metric in zip(axes, metrics):
        ylabel, yf = quantity(metric)
        for g, (other, pts) in enumerate(groups.items()):
            pts = sorted(pts, key=lambda p: p["point"][key])
            s = [p["metrics"].get(metric) or {} for p in pts]
            y = [np.nan if v.get("mean") is None else v["mean"] * yf for v in s]
            e = [0.0 if v.get("half_width") is None else v["half_width"] * yf for v in s]
            label = ", ".join(_value(k, v) for k, v in zip(others, other)) or "mean, 95 % CI"
            st = figures.contact_style(g)
            ax.errorbar([p["point"][key] * xf for p in pts], y, yerr=e, capsize=3, lw=1.2, label=label,
                        **{k: st[k] for k in ("color", "marker", "ls", "markerfacecolor", "markersize")})
        ax.set_ylabel(ylabel.replace(" [", "\n["), fontsize=9)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel(xlabel)
    xs = sorted({p["point"][key] * xf for p in result["points"]})
    if len(xs) <= 8:
        axes[-1].set_xticks(xs, [f"{x:g}" for x in xs])  # the values swept, as given
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="upper center", bbox_to_anchor=(0.5, 0.985 - 0.3 / fig.get_figheight()),
               ncol=min(len(labels), 3), fontsize=8, frameon=False)
    fig.suptitle(f"{result['task']} ({result['controller']}): last trial of {result['trials']}, mean and 95 % CI "
                 f"over {len(result['seeds'])} seed(s)", fontsize=10)
    fig.tight_layout(rect=(0, 0.02, 1, 1 - 0.6 / fig.get_figheight()))
    stamp = f"task {result['task']}, seeds {_seeds(result['seeds'])}, {result['controller']} controller"
    return figures.save(fig, path, formats, stamp)


def table(result: dict, metrics: tuple[str, ...]) -> str:
    """The metrics per grid point, mean +- 95 % CI half width, in aligned columns (units as plotted)."""
    head = [quantity(k)[0] for k in result["parameters"]] + ["runs"] + [quantity(m)[0] for m in metrics]
    rows = []
    for p in result["points"]:
        cells = [f"{p['point'][k] * quantity(k)[1]:g}" for k in result["parameters"]] + [str(p["runs"])]
        for m in metrics:
            s, f = p["metrics"].get(m), quantity(m)[1]
            cells.append("n/a" if not s or s["mean"] is None else f"{s['mean'] * f:.4g}"
                         + ("" if s["half_width"] is None else f" +- {s['half_width'] * f:.2g}"))
        rows.append(cells)
    widths = [max(len(r[i]) for r in [head, *rows]) for i in range(len(head))]
    lines = [f"{result['task']} ({result['controller']}), last of {result['trials']} trials, mean +- 95 % CI over "
             f"{len(result['seeds'])} seed(s)"]
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in [head, *rows]]
    return "\n".join(lines)


def _value(key: str, v: float) -> str:
    label, f = quantity(key)
    name, _, unit = label.partition(" [")
    return f"{name} = {v * f:g}" + (f" {unit.rstrip(']')}" if unit else "")


def _seeds(seeds: list[int]) -> str:
    s = sorted(seeds)
    return f"{s[0]}-{s[-1]}" if s == list(range(s[0], s[-1] + 1)) and len(s) > 1 else ",".join(map(str, s))
