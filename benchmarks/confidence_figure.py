"""The confidence (lambda) sweep's figure in the README: static/confidence_sweep.png.

Reads the sweep.json of three sweeps (each ``python app.py --headless ... --sweep
controller.confidence=0.5,0.9,0.99,0.999``) and draws, against the confidence, the time in the
transition phase and the peak impact force of the last trial, mean +- 95 % CI over the seeds:

    python app.py --headless --task zigzag_paper --trials 3 --seeds 0-4 \\
        --sweep controller.confidence=0.5,0.9,0.99,0.999 --out runs/conf_zigzag_paper
    python app.py --headless --task three_contacts_paper --trials 3 --seeds 0-4 \\
        --sweep controller.confidence=0.5,0.9,0.99,0.999 --out runs/conf_three_contacts_paper
    python app.py --headless --task zigzag --trials 1 --seeds 0-4 --sweep contact.table.std_m=0.015 \\
        --sweep controller.confidence=0.5,0.9,0.99,0.999 --out runs/conf_zigzag_confident
    python benchmarks/confidence_figure.py runs/conf_zigzag_paper runs/conf_three_contacts_paper \\
        runs/conf_zigzag_confident --out static/confidence_sweep.png
"""

from __future__ import annotations

import argparse
import json
import pathlib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def peak_impact_key(metrics: dict) -> list[str]:
    return [k for k in metrics if k.startswith("last.contact.") and k.endswith(".impact_force_n")]


def curve(sweep_dir: pathlib.Path):
    """(label, confidences, time mean, time half width, impact mean, impact half width, trials)."""
    s = json.loads((sweep_dir / "sweep.json").read_text())
    conf, t, th, f, fh = [], [], [], [], []
    for p in s["points"]:
        m = p["metrics"]
        conf.append(p["point"]["controller.confidence"])
        t.append(m["last.transition_time_s"]["mean"])
        th.append(m["last.transition_time_s"]["half_width"] or 0.0)
        # the peak impact: the largest contact's mean (its CI); per seed maxima are in the run dirs
        keys = peak_impact_key(m)
        k = max(keys, key=lambda k: m[k]["mean"] or 0.0)
        f.append(m[k]["mean"])
        fh.append(m[k]["half_width"] or 0.0)
    extra = [f"{k.split('.')[-2]} std {100 * v:g} cm" if k.endswith(".std_m") else f"{k}={v}"
             for k, v in s["points"][0]["point"].items() if k != "controller.confidence"]
    label = f"{s['task']}" + (f" ({', '.join(extra)})" if extra else "") + f", trial {s['trials']}"
    return label, conf, t, th, f, fh, len(s["seeds"])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("sweeps", nargs="+", type=pathlib.Path)
    ap.add_argument("--out", type=pathlib.Path, default=pathlib.Path("static/confidence_sweep.png"))
    args = ap.parse_args(argv)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 4))
    for d, marker in zip(args.sweeps, "osd^v"):
        label, conf, t, th, f, fh, n = curve(d)
        x = list(range(len(conf)))
        a1.errorbar(x, t, yerr=th, marker=marker, capsize=3, label=f"{label} ({n} seeds)")
        a2.errorbar(x, f, yerr=fh, marker=marker, capsize=3, label=f"{label} ({n} seeds)")
        ticks = [f"{c:g}" for c in conf]
    for a, y in ((a1, "time in the transition phase [s]"), (a2, "peak impact force [N]")):
        a.set_xticks(range(len(ticks)), ticks)
        a.set_xlabel("confidence of the region (lambda = chi2.ppf(confidence, 3))")
        a.set_ylabel(y)
        a.grid(alpha=0.3)
    a2.axhline(8.0, color="grey", lw=0.8, ls="--", label="target 8 N")
    handles, labels = a2.get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=4, frameon=False)
    fig.suptitle("The confidence sweep: last trial, mean +- 95 % CI over seeds", fontsize=10)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=110)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
