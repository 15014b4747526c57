"""The charts of a replay page, drawn in the page and following its playhead.

viser records the scene, not the GUI, so a replay page (:mod:`cc_viz.viz.record`) carries the
trial's charts itself: the series (path speed: original, retimed, actual; |acceleration|; |F| with
each contact's F_d; alpha), thinned to at most :data:`MAX_POINTS` points, as JSON in the page, and
a small script that draws them on canvases (no library, nothing fetched) and moves a cursor over
every chart to the player's time, with each series' value there in the legend. The time is read
from viser's player (its slider's ``aria-valuenow``) ten times a second; the panel's
``data-playhead`` attribute and each cursor's ``data-t`` say what is shown (for tests).

Building this takes milliseconds (the matplotlib figure it replaces took 1-3 s of a download).
"""

from __future__ import annotations

import html as html_mod
import json

import numpy as np

from cc_viz.batch.replay import Tape
from cc_viz.viz.path_model import contact_colors

#: Most points per series in the page (the charts are ~320 px wide).
MAX_POINTS = 800


def _idx(n: int) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, MAX_POINTS)).round().astype(int)) if n else np.zeros(0, int)


def _r(a, digits: int = 4) -> list:
    return [round(float(x), digits) if np.isfinite(x) else None for x in np.asarray(a, float)]


def chart_data(tape: Tape) -> dict:
    """The charts as plain data: ``t`` [s], ``duration``, ``entries`` ((contact, time [s], css
    colour)) and ``charts`` (each: ``title``, ``unit``, ``series`` of label, colour, dash, y)."""
    s = tape.series
    n = len(s["t"])
    idx = _idx(n)
    edges = np.append(idx, n)
    a_bin = np.add.reduceat(np.asarray(s["a"], float), idx) / np.maximum(np.diff(edges), 1) if n else []
    force = np.linalg.norm(np.asarray(s["force"], float)[idx], axis=1) if n else []
    names = list(tape.task.contact_names)
    colors = {nm: f"rgb({r},{g},{b})" for nm, (r, g, b) in zip(names, contact_colors(len(names)))}
    targets = [{"label": f"F_d {nm}", "color": colors.get(nm, "#888"), "dash": True, "y": _r(np.full(len(idx), f))}
               for nm, f in tape.target_forces.items()]
    charts = [
        {"title": "Path speed", "unit": "m/s", "series": [
            {"label": "original P", "color": "#888888", "dash": True, "y": _r(np.asarray(s["v_nominal"])[idx])},
            {"label": "retimed plan", "color": "#e08a00", "dash": False, "y": _r(np.asarray(s["v_plan"])[idx])},
            {"label": "actual", "color": "#2166c4", "dash": False, "y": _r(np.asarray(s["v"])[idx])}]},
        {"title": "Acceleration", "unit": "m/s²", "series": [
            {"label": "|a|", "color": "#2166c4", "dash": False, "y": _r(a_bin)}]},
        {"title": "End-effector force", "unit": "N", "series": [
            {"label": "|F|", "color": "#c62828", "dash": False, "y": _r(force, 3)}, *targets]},
        {"title": "Controller activation α", "unit": "", "range": [0, 1.05], "series": [
            {"label": "α", "color": "#2e7d32", "dash": False, "y": _r(np.asarray(s["alpha"])[idx], 3)}]},
    ]
    entries = [[nm, float(t), colors.get(nm, "#888")] for nm, t in tape.region_entries]
    return {"t": _r(np.asarray(s["t"])[idx]), "duration": tape.duration_s, "entries": entries, "charts": charts}


def charts_html(tape: Tape) -> str:
    """The folding panel of the trial's charts, their data and the script that draws them."""
    title = html_mod.escape(f"cc-viz replay: {tape.task.name}, trial {tape.index} ({tape.status}, "
                            f"{tape.duration_s:.2f} s)")
    data = json.dumps(chart_data(tape), separators=(",", ":")).replace("</", "<\\/")
    return (
        '<details id="cc-viz-charts" open data-playhead="" style="position:fixed;right:8px;top:8px;z-index:1000;'
        'width:min(340px,40vw);max-height:calc(100vh - 80px);overflow:auto;background:rgba(255,255,255,0.94);'
        'border:1px solid #ccc;border-radius:6px;padding:4px 8px;font:12px sans-serif">'
        f'<summary style="cursor:pointer"><b>{title}</b></summary>'
        '<div>The charts follow the player below: the dark line is the time shown in the 3-D view; the '
        'legend gives each value there. Dashed verticals: a region of a contact entered.</div>'
        '<div id="cc-viz-chart"></div>'
        f'<script type="application/json" id="cc-viz-chart-data">{data}</script>'
        f'<script>{_SCRIPT}</script></details>')


_SCRIPT = r"""
(function () {
  var D = JSON.parse(document.getElementById("cc-viz-chart-data").textContent);
  var root = document.getElementById("cc-viz-chart"), box = document.getElementById("cc-viz-charts");
  var W = 320, H = 120, L = 42, R = 8, T = 8, B = 18, t = D.t, t0 = t[0] || 0, t1 = t[t.length - 1] || 1;
  if (t1 <= t0) t1 = t0 + 1;
  function X(v) { return L + (v - t0) / (t1 - t0) * (W - L - R); }
  function nice(lo, hi) {
    var span = hi - lo || 1, step = Math.pow(10, Math.floor(Math.log10(span / 3)));
    [1, 2, 5, 10].some(function (m) { if (span / (m * step) <= 4) { step = m * step; return true; } });
    var out = []; for (var v = Math.ceil(lo / step) * step; v <= hi + 1e-9; v += step) out.push(+v.toFixed(6));
    return out;
  }
  function at(s, k) { return s.y[Math.max(0, Math.min(k, s.y.length - 1))]; }
  var panels = D.charts.map(function (c) {
    var ys = [].concat.apply([], c.series.map(function (s) { return s.y; })).filter(function (v) { return v !== null; });
    var lo = c.range ? c.range[0] : Math.min(0, Math.min.apply(null, ys)), hi = c.range ? c.range[1] : Math.max.apply(null, ys);
    if (!(hi > lo)) hi = lo + 1;
    function Y(v) { return T + (1 - (v - lo) / (hi - lo)) * (H - T - B); }
    var div = document.createElement("div"); div.className = "cc-viz-panel";
    div.style.cssText = "position:relative;margin:6px 0";
    div.innerHTML = "<div style='font-weight:bold'>" + c.title + (c.unit ? " [" + c.unit + "]" : "") + "</div>";
    var wrap = document.createElement("div"); wrap.style.cssText = "position:relative;width:" + W + "px;height:" + H + "px";
    var cv = document.createElement("canvas"); cv.width = W; cv.height = H; wrap.appendChild(cv);
    var cur = document.createElement("div"); cur.className = "cc-viz-cursor";
    cur.style.cssText = "position:absolute;top:" + T + "px;height:" + (H - T - B) + "px;width:0;border-left:2px solid #444;left:" + L + "px";
    wrap.appendChild(cur); div.appendChild(wrap);
    var leg = document.createElement("div"); leg.className = "cc-viz-legend"; div.appendChild(leg);
    root.appendChild(div);
    var g = cv.getContext("2d"); g.font = "10px sans-serif"; g.strokeStyle = "#ddd"; g.fillStyle = "#333";
    nice(lo, hi).forEach(function (v) {
      g.beginPath(); g.moveTo(L, Y(v)); g.lineTo(W - R, Y(v)); g.stroke(); g.fillText(String(v), 2, Y(v) + 3);
    });
    nice(t0, t1).forEach(function (v) { g.fillText(String(v), X(v) - 6, H - 4); });
    D.entries.forEach(function (e) {
      g.save(); g.setLineDash([4, 3]); g.strokeStyle = e[2]; g.beginPath(); g.moveTo(X(e[1]), T); g.lineTo(X(e[1]), H - B); g.stroke(); g.restore();
    });
    c.series.forEach(function (s) {
      g.save(); g.strokeStyle = s.color; g.lineWidth = 1.4; if (s.dash) g.setLineDash([5, 4]); g.beginPath();
      var pen = false;
      s.y.forEach(function (v, k) { if (v === null) { pen = false; return; } if (pen) g.lineTo(X(t[k]), Y(v)); else g.moveTo(X(t[k]), Y(v)); pen = true; });
      g.stroke(); g.restore();
    });
    return {c: c, cur: cur, leg: leg};
  });
  function show(time) {
    var k = 0; while (k + 1 < t.length && t[k + 1] <= time) k++;
    box.setAttribute("data-playhead", time.toFixed(3));
    panels.forEach(function (p) {
      p.cur.style.left = X(Math.max(t0, Math.min(t1, time))) + "px"; p.cur.setAttribute("data-t", time.toFixed(3));
      p.leg.innerHTML = "t = " + time.toFixed(2) + " s" + p.c.series.map(function (s) {
        var v = at(s, k); return " · <span style='color:" + s.color + "'>" + s.label + " " + (v === null ? "–" : (+v).toPrecision(3)) + "</span>";
      }).join("");
    });
  }
  function playhead() {
    var best = null;
    document.querySelectorAll("[role=slider][aria-valuemax]").forEach(function (el) {
      if (Math.abs(parseFloat(el.getAttribute("aria-valuemax")) - D.duration) < 0.5) best = el;
    });
    return best ? parseFloat(best.getAttribute("aria-valuenow")) : null;
  }
  var last = null;
  show(t0);
  setInterval(function () { var v = playhead(); if (v !== null && v !== last) { last = v; show(t0 + v); } }, 100);
})();
"""
