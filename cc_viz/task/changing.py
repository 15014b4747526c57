"""The changing-contact family of generated tasks: slanted surfaces, contacts made and broken, a
tool that tilts and turns, rough, stiff and soft surfaces.

A seed draws each of these on its own:

- the surface: the table, a platform 2-10 cm high on it, or a ramp (a slab tilted 10-40 degrees
  in any direction, its normal given in the task file);
- the approach: along the surface's normal, or up to 30 degrees off it (never along one axis);
- the tool: upright, tilted 10-35 degrees from vertical, or turning from one tilt to another
  along the slide or the move;
- what happens in contact: a slide of 5-12 cm along the surface, pressing along its normal;
- a lift-off and re-touch: the contact released by a lift of 3-8 cm, a move of 8-18 cm and a
  second contact on the same surface (its own belief);
- a final lift-off releasing the last contact (else the task ends holding it);
- the surface's friction 0.1-1.0 and its contact stiffness (solref 0.004 s, steel-like; 0.01 s;
  the tip's own 0.03 s; or 0.05 s, rubber-like); a fifth of the seeds move the surface 2-4 cm
  along its normal after trial 3.

Every contact's truth is the plane its tip centre touches: the point where the nominal path
touches it and the surface's normal (``ContactTruth.error_m``). Written numbers are rounded
first and the truth computed from them, as in ``generate``.

    gen = generate(7)   # changing_7: deterministic; validated as any task file is
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.spatial.transform import Rotation

from cc_viz.model import reach, robot, rotations
from cc_viz.task import generated as base
from cc_viz.task.generated import ContactTruth, Generated, _Box, _r, _r5, _round3
from cc_viz.task.load import load_task
from cc_viz.task.schema import TaskError

__all__ = ["generate", "NAME"]

NAME = "changing"
R_TIP = robot.TIP_RADIUS_M
PRESS_N = base.PRESS_N
OVERSHOOT_M = base.OVERSHOOT_M
TILT_DEG, RAMP_DEG, APPROACH_OFF_DEG = (10.0, 35.0), (10.0, 40.0), 30.0
MU = (0.1, 1.0)
SOLREF_S = (0.004, 0.01, None, 0.05)  # steel-like, stiff, the tip's own, rubber-like
# Per contact stiffness: the target impact forces [N] and Eq. 4's beta [(m/s)/N]. A calibrated
# task sets beta near 0.5 / slope of the surface's force-velocity line (measured on the table:
# ~420, ~270, ~130 and ~80 N/(m/s); on a 36 deg ramp the soft one gives ~20), as the built-ins'
# 0.003 is for the tip's own 130. A soft surface gives ~3 N (the contact threshold) up to
# 0.04 m/s and 4.6 N at 0.12 m/s on a 36 deg ramp: its targets stay low.
TARGETS_N = {0.004: (5.0, 15.0), 0.01: (4.0, 15.0), None: (4.0, 15.0), 0.05: (4.0, 6.0)}
BETA = {0.004: 0.0015, 0.01: 0.002, None: 0.003, 0.05: 0.008}
MOVE_PROBABILITY = 0.2
# The hold after the last contact [s]: the framework blends back to its default law over T = 0.4 s
# of it, and a press along a slanted normal overshoots then (changing_0's 37 deg ramp: 9.5 N of 5 N
# at the blend's end, 8.1 N when a 0.5 s hold ended); by 1 s it has settled.
HOLD_S = 1.0
RAMP_HALF = (0.2, 0.09, 0.02)  # along the contour line, along the slope, thickness [m]
# Where contact points may lie (inside the generated family's box, a little further in).
X_RANGE, Y_RANGE, RADIUS_RANGE = (0.32, 0.66), (-0.28, 0.28), (0.34, 0.70)
_DOWN = np.array([0.0, 1.0, 0.0, 0.0])  # the tool pointing straight down (wxyz)


def _unit(v) -> np.ndarray:
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _horizontal(rng) -> np.ndarray:
    a = rng.uniform(0.0, 2.0 * math.pi)
    return np.array([math.cos(a), math.sin(a), 0.0])


def _tilt(rng, degrees: float) -> np.ndarray:
    """The tool turned from pointing down by ``degrees`` about a random horizontal axis (wxyz)."""
    axis = _horizontal(rng)
    q = rotations.matrix_to_quat(Rotation.from_rotvec(math.radians(degrees) * axis).as_matrix()
                                 @ rotations.quat_to_matrix(_DOWN))
    return np.round(q / np.linalg.norm(q), 6)


def _in_box(p) -> bool:
    return (X_RANGE[0] <= p[0] <= X_RANGE[1] and Y_RANGE[0] <= p[1] <= Y_RANGE[1]
            and RADIUS_RANGE[0] <= math.hypot(p[0], p[1]) <= RADIUS_RANGE[1])


def _reachable(poses) -> bool:
    return all(_in_box(p) and reach.reach_error(p, q) < 10 * reach.REACH_TOL for p, q in poses)


def _surface(rng) -> dict:
    """The surface the contacts are on: its normal n, the plane offset d of the tip centre
    (n . p = d at touch), its boxes, its contour direction (a tangent along which it is long)."""
    kind = str(rng.choice(["table", "platform", "ramp"], p=[0.3, 0.25, 0.45]))
    mu, solref = _r(rng.uniform(*MU)), SOLREF_S[int(rng.integers(len(SOLREF_S)))]
    return {"kind": kind, "mu": mu, "solref": solref,
            "height": _r(rng.uniform(0.02, 0.10)) if kind == "platform" else 0.0,
            "theta": math.radians(rng.uniform(*RAMP_DEG)) if kind == "ramp" else 0.0,
            "downhill": _horizontal(rng)}


def _plan(rng, S: dict) -> dict:
    """What the tool does (independent of where): slide, lift and re-touch, final lift, tool."""
    tool = str(rng.choice(["upright", "tilted", "turning"], p=[0.35, 0.4, 0.25]))
    return {"slide": _r(rng.uniform(0.05, 0.12)) if rng.random() < 0.6 else 0.0,
            "retouch": bool(rng.random() < 0.6), "lift": _r(rng.uniform(0.03, 0.08)),
            "move": _r(rng.uniform(0.08, 0.18)), "final_lift": bool(rng.random() < 0.5),
            "tool": tool, "tilt": [_tilt(rng, rng.uniform(*TILT_DEG)) if tool != "upright" else _DOWN,
                                   _tilt(rng, rng.uniform(*TILT_DEG)) if tool == "turning" else None],
            "approach_off": math.radians(rng.uniform(0.0, APPROACH_OFF_DEG)) if rng.random() < 0.6 else 0.0,
            "up": _r(rng.uniform(0.12, 0.2)), "slide_sign": int(rng.choice([-1, 1])),
            "move_sign": int(rng.choice([-1, 1]))}


def _geometry(rng, S: dict, A: dict) -> dict | None:
    """Points on the surface (touch 1, slide end, touch 2) and the boxes, or None (out of reach)."""
    n = _unit(np.array([0.0, 0.0, 1.0]) * math.cos(S["theta"]) + S["downhill"] * math.sin(S["theta"]))
    n = np.round(n, 6)
    n /= np.linalg.norm(n)
    contour = _unit(np.cross(n, S["downhill"])) if S["kind"] == "ramp" else _horizontal(rng)
    if S["kind"] == "ramp":
        along = A["slide_sign"] * contour
        step = A["move_sign"] * contour if A["move_sign"] == A["slide_sign"] else along  # stay on the slab
    else:
        along, step = A["slide_sign"] * contour, _unit(_horizontal(rng))
    c1 = np.array([rng.uniform(*X_RANGE), rng.uniform(*Y_RANGE), 0.0])
    top = S["height"] if S["kind"] != "ramp" else rng.uniform(0.05, 0.09)  # surface height at c1
    c1[2] = top + R_TIP / n[2] if S["kind"] == "ramp" else top + R_TIP  # tip centre on the plane
    c1 = _round3(c1)
    d = _r5(float(n @ c1))
    ends = [c1, _round3(c1 + A["slide"] * along)]
    c2 = _round3(ends[1] + A["move"] * step) if A["retouch"] else None
    pts = ends + ([c2] if c2 is not None else [])
    pts = [_round3(p - (float(n @ p) - d) * n) for p in pts]  # exactly on the rounded plane
    boxes = [_Box("table", (0.45, 0.0, -0.02), (0.6, 0.6, 0.02),
                  _r(S["mu"]) if S["kind"] == "table" else 0.3, "0.62 0.5 0.38 1",
                  None, S["solref"] if S["kind"] == "table" else None)]
    if S["kind"] == "platform":
        P = np.array(pts)
        lo = [_r(P[:, 0].min() - 0.1), _r(P[:, 1].min() - 0.1), 0.0]
        hi = [_r(P[:, 0].max() + 0.1), _r(P[:, 1].max() + 0.1), S["height"]]
        boxes.append(dataclasses.replace(base._box("platform", lo, hi, S["mu"], "0.5 0.55 0.45 1"),
                                         solref_s=S["solref"]))
    elif S["kind"] == "ramp":
        P = np.array(pts)
        mid = P.mean(axis=0)
        if np.max(np.abs((P - mid) @ contour)) > RAMP_HALF[0] - 0.05:
            return None  # the points would not fit on the slab with a 5 cm margin
        face = mid - R_TIP * n  # the top face's centre (the tip centre is R above it)
        centre = face - RAMP_HALF[2] * n
        R = np.column_stack([contour, _unit(np.cross(n, contour)), n])
        q = rotations.matrix_to_quat(R)
        boxes.append(_Box("ramp", tuple(_r5(v) for v in centre), RAMP_HALF, S["mu"], "0.45 0.55 0.7 1",
                          tuple(float(v) for v in q / np.linalg.norm(q)), S["solref"]))
        # The box is written rounded: the truth is the plane through its written face.
        b = boxes[-1]
        n = rotations.quat_to_matrix(np.array(b.quat))[:, 2]
        d = float(n @ (np.array(b.pos) + b.size[2] * n)) + R_TIP
        pts = [p - (float(n @ p) - d) * n for p in pts]
    return {"n": n, "d": d, "pts": pts, "boxes": boxes, "surface": "ramp" if S["kind"] == "ramp" else S["kind"]}


def _approach(A: dict, n: np.ndarray, rng) -> np.ndarray:
    """The unit direction the tool comes in along: -n, or up to 30 degrees off it."""
    if A["approach_off"] == 0.0:
        return -n
    side = _unit(np.cross(n, _horizontal(rng)))
    return _unit(-n * math.cos(A["approach_off"]) + side * math.sin(A["approach_off"]))


def _guess(rng, p_true: np.ndarray, n: np.ndarray) -> tuple[list, list]:
    """2-12 cm off the truth, mostly along the normal (short of or beyond), inside 2.5 sigma,
    std 3-8 cm per axis (as the axis family's)."""
    std = np.array([_r(rng.uniform(0.03, 0.08)) for _ in range(3)])
    for _ in range(1000):
        u = _unit(rng.normal(size=3))
        if abs(float(u @ n)) < 0.6:
            continue
        dist = min(rng.uniform(0.02, 0.12), 2.5 / float(np.linalg.norm(u / std)))
        g = _round3(p_true + dist * u)
        if dist >= 0.02 and -0.1 <= g[2] <= 1.0:  # (the task file's workspace box)
            return g.tolist(), std.tolist()
    raise RuntimeError("no guess")  # pragma: no cover


def _dur(a, b, qa=None, qb=None) -> float:
    """A segment's nominal duration: peak speed ~0.15-0.2 m/s, and a turn at most ~0.6 rad/s."""
    turn = 0.0 if qa is None or qb is None else 2.0 * math.acos(min(1.0, abs(float(np.dot(qa, qb)))))
    return _r(0.8 + max(float(np.linalg.norm(np.asarray(b) - a)) / 0.12, turn / 0.6))


def _task(seed: int, rng, S: dict, A: dict, G: dict) -> tuple[dict, list[ContactTruth]] | None:
    n, pts, surface = G["n"], G["pts"], G["surface"]
    q1 = A["tilt"][0]
    q_end = A["tilt"][1] if A["tilt"][1] is not None else q1
    a1 = _approach(A, n, rng)
    start = _round3(pts[0] - A["up"] * a1)
    names = ["first", "second"] if A["retouch"] else [surface]
    segs, poses = [], [(start, q1)]

    def seg(end, turn_to=None, **kw):
        prev = start if not segs else np.array(segs[-1]["position_m"])
        s = {"position_m": _round3(end).tolist(), "duration_s": _dur(prev, end, q1, turn_to), **kw}
        if turn_to is not None:
            s["orientation_wxyz"] = turn_to.tolist()
        segs.append(s)
        return s

    seg(pts[0] + OVERSHOOT_M * a1, contact=names[0])
    poses.append((pts[0], q1))
    turns = A["tool"] == "turning"
    if A["slide"] > 0.0:
        seg(pts[1], turn_to=q_end if turns and not A["retouch"] else None)
        poses.append((pts[1], q_end if turns and not A["retouch"] else q1))
    last = 0
    if A["retouch"]:
        lift = pts[1] + A["lift"] * n
        seg(lift, release=[names[0]])
        a2 = _approach(A, n, rng)
        hover = pts[2] - A["lift"] * a2
        seg(hover, turn_to=q_end if turns else None)
        seg(pts[2] + OVERSHOOT_M * a2, contact=names[1])
        poses += [(lift, q1), (hover, q_end), (pts[2], q_end)]
        last = 1
    here = pts[2] if A["retouch"] else pts[1]  # the last contact's point (pts[1] = pts[0] without a slide)
    segs.append({"position_m": _round3(here).tolist(), "duration_s": HOLD_S})  # hold, pressing
    if A["final_lift"]:
        up = here + 0.04 * n
        lift_turns = turns and not (A["slide"] or A["retouch"])  # else it has turned already
        seg(up, turn_to=q_end if lift_turns else None, release=[names[last]])
        poses.append((up, q_end))
    elif turns and not (A["slide"] or A["retouch"]):
        A["tool"] = "tilted"  # nowhere to turn: a hold may not
    if not _reachable([(np.asarray(p, float), np.asarray(q, float)) for p, q in poses]):
        return None
    truth, contacts = _contacts(rng, S, names, pts, n, surface)
    length = sum(float(np.linalg.norm(np.asarray(b["position_m"]) - a))
                 for a, b in zip([start] + [s["position_m"] for s in segs[:-1]], segs))
    v = min(c["approach_velocity_mps"] for c in contacts)
    d = {"name": f"{NAME}_{seed}", "environment": f"{NAME}_{seed}.xml", "seed": seed,
         "start_position_m": start.tolist(), "orientation_wxyz": q1.tolist(),
         "controller": {"timeout_s": float(max(30, 10 * math.ceil((length / v + 15) / 10)))},
         "segment": segs, "contact": contacts}
    return d, truth


def _contacts(rng, S: dict, names: list[str], pts, n, surface: str) -> tuple[list[ContactTruth], list[dict]]:
    """The truth and the task's [[contact]] of each contact made (at pts[0], the second at pts[2])."""
    truth, contacts = [], []
    for k, name in enumerate(names):
        p = pts[0] if k == 0 else pts[2]
        axis = int(np.argmax(np.abs(n)))
        truth.append(ContactTruth(name, surface, axis, -int(np.sign(n[axis])), float(p[axis]),
                                  tuple(float(v) for v in p), tuple(float(v) for v in n)))
        guess, std = _guess(rng, p, n)
        c = {"name": name, "surface": surface, "guess_m": guess, "std_m": std,
             "target_force_n": round(float(rng.uniform(*TARGETS_N[S["solref"]])), 1),
             "approach_velocity_mps": round(float(rng.uniform(0.03, 0.06)), 3), "beta": BETA[S["solref"]],
             "press_n": PRESS_N}
        c["normal"] = [round(float(v), 9) + 0.0 for v in n]  # the surface's, from its geometry
        contacts.append(c)
    return truth, contacts


def _moves(rng, S: dict, G: dict) -> list[dict]:
    if rng.random() >= MOVE_PROBABILITY or S["kind"] == "table":
        return []  # the table carries the robot's world: it stays
    shift = [_r(v) for v in G["n"] * _r(rng.uniform(0.02, 0.04)) * float(rng.choice([-1, 1]))]
    if S["kind"] == "platform" and S["height"] + shift[2] < 0.01:
        shift = [_r(-v) for v in shift]
    return [{"after_trial": base.MOVE_AFTER_TRIAL, "geom": G["surface"], "shift_m": shift}]


def generate(seed: int) -> Generated:
    """The changing-family task of this seed (deterministic, no simulation)."""
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([seed, 27])  # 27: the issue that asked for it
    for _ in range(200):
        S = _surface(rng)
        A = _plan(rng, S)
        G = _geometry(rng, S, A)
        if G is None:
            continue
        built = _task(seed, rng, S, A, G)
        if built is None:
            continue
        d, truth = built
        moves = _moves(rng, S, G)
        if moves:
            moved = [p for t in truth for p in (np.add(t.point_m, moves[0]["shift_m"]),)]
            if not _reachable([(p, np.asarray(d["orientation_wxyz"])) for p in moved]):
                moves = []
            else:
                d["move"] = moves
        header = _header(seed, S, A, truth, moves)
        mjcf = base._mjcf(seed, G["boxes"], NAME, "a surface of the changing-contact family")
        toml = base._toml(d, header)
        path = base._write_files(base._cache_dir(toml + mjcf), f"{NAME}_{seed}", toml, mjcf)
        try:
            task = load_task(path)
        except TaskError as exc:  # a waypoint between the checked poses out of reach: draw again
            if "reachable workspace" not in str(exc):
                raise
            continue
        return Generated(seed=seed, task=task, toml=toml, mjcf=mjcf, truth=tuple(truth))
    raise RuntimeError(f"seed {seed}: no task in reach")  # pragma: no cover


def _header(seed: int, S: dict, A: dict, truth: list[ContactTruth], moves: list[dict]) -> str:
    surface = (f"a ramp tilted {math.degrees(S['theta']):.0f} deg" if S["kind"] == "ramp" else
               f"the platform ({S['height'] * 100:.0f} cm)" if S["kind"] == "platform" else "the table")
    solref = S["solref"] or "the tip's"
    lines = [f"# {NAME}_{seed}: a task made by cc_viz.task.changing (seed {seed}); geometry in {NAME}_{seed}.xml.",
             f"# Surface: {surface}, friction {S['mu']}, solref {solref}; tool {A['tool']};"
             f" slide {A['slide']} m; {'lift-off and re-touch' if A['retouch'] else 'one contact'};"
             f" {'final lift-off' if A['final_lift'] else 'ends holding'}.",
             "# True tip-centre touch plane of each contact (n . p = d):"]
    for t in truth:
        lines.append(f"#   {t.name}: n = {np.round(t.normal, 4).tolist()}, d = {float(t.normal @ t.point_m):.4f} m")
    for m in moves:
        lines.append(f"# After trial {m['after_trial']} the geom {m['geom']!r} moves by {m['shift_m']} m "
                     "(the framework is not told).")
    return "\n".join(lines)
