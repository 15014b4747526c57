"""Generated tasks: seed -> a task of the changing-contact family, its MJCF world and ground truth.

A generated task is the three_contacts task in new geometry: down onto a support (the table at
z = 0, or a platform box 2-12 cm high on it), slide along +-x or +-y to a low wall, slide along the
wall to a stop (or only the first one or two of these), then hold. Target forces 4-15 N, initial
guesses 2-12 cm off in random directions (short of and beyond the surface), std 3-8 cm per axis.
In about a quarter of the seeds one surface (and what stands on it) moves 2-5 cm along its normal
after trial 3. Nothing here simulates: the geometry is built, so the truth is known exactly.

    gen = generate(7)            # deterministic; the task is validated as any task file is
    gen.truth_at(trial=5)        # each contact's true tip-centre coordinate along its axis
    generated.write(gen, "runs/generated")  # generated_7.toml + .xml, runnable with --task

Conventions: world frame [m]; the end-effector point is the centre of the tip sphere (radius
``robot.TIP_RADIUS_M``), so a contact's truth is the surface's face coordinate minus the radius
along the approach direction. Every number written is rounded to 0.1 mm first and the truth is
computed from the rounded numbers, so the files and the truth agree exactly.
"""

from __future__ import annotations

import math

import numpy as np

from cc_viz.model import robot
from cc_viz.task.generated import (
    MOVE_AFTER_TRIAL, OVERSHOOT_M, PRESS_N, ContactTruth, Generated, _box, _Box, _cache_dir, _mjcf, _r, _round3, _toml,
    _write_files,
)
from cc_viz.task.load import load_task

__all__ = ["generate"]

R_TIP = robot.TIP_RADIUS_M
MOVE_PROBABILITY = 0.25
WALL_H, STOP_H = 0.06, 0.05  # low, so the wrist (~12 cm above the tip) passes over them
THICK = 0.04               # wall and stop thickness [m]
# Where contact points may lie (tool pointing down, comfortably inside the Panda's reach).
X_RANGE, Y_RANGE, RADIUS_RANGE = (0.30, 0.70), (-0.30, 0.30), (0.32, 0.72)
AXIS_NAMES = "xyz"
# Sliding friction, within the built-in three_contacts' range: sliding while pressing PRESS_N on the
# support and the wall then resists with at most 5 (0.3 + 0.2) = 2.5 N, under the 3 N contact
# threshold. (With 0.25-0.4 and 0.15-0.35 the resistance reached 3.4 N and the framework and the
# cautious baseline "detected" the stop at the start of the slide along the wall.)
MU_SUPPORT, MU_WALL, MU_STOP = (0.2, 0.3), (0.1, 0.2), (0.3, 0.4)


# ----------------------------------------------------------------------------- geometry


def _in_reach(p) -> bool:
    x, y = p[0], p[1]
    return (X_RANGE[0] <= x <= X_RANGE[1] and Y_RANGE[0] <= y <= Y_RANGE[1]
            and RADIUS_RANGE[0] <= math.hypot(x, y) <= RADIUS_RANGE[1])


def _unit(axis: int, sign: int) -> np.ndarray:
    e = np.zeros(3)
    e[axis] = sign
    return e


def _layout(rng: np.random.Generator) -> dict:
    """Sample the geometry (rejection sampling until every point, moved or not, is in reach)."""
    n = int(rng.choice([1, 2, 3], p=[0.25, 0.35, 0.40]))
    platform = bool(rng.random() < 0.5)
    z_top = _r(rng.uniform(0.02, 0.12)) if platform else 0.0
    a1, s1 = int(rng.integers(2)), int(rng.choice([-1, 1]))          # wall normal axis / approach sign
    a2, s2 = 1 - a1, int(rng.choice([-1, 1]))                        # slide along the wall
    l1, l2 = _r(rng.uniform(0.11, 0.20)), _r(rng.uniform(0.10, 0.20))
    move = None
    if rng.random() < MOVE_PROBABILITY:
        which = int(rng.integers(n))                                 # 0 support, 1 wall, 2 stop
        move = (which, _r(rng.uniform(0.02, 0.05)) * int(rng.choice([-1, 1])))
    for _ in range(1000):
        c1 = np.array([_r(rng.uniform(*X_RANGE)), _r(rng.uniform(*Y_RANGE)), _r(z_top + R_TIP)])
        c2, c3 = c1 + l1 * _unit(a1, s1), c1 + l1 * _unit(a1, s1) + l2 * _unit(a2, s2)
        pts = [c1, c2, c3][:n]
        if move is not None:  # the moved points must be reachable too
            which, d = move
            axis = (2, a1, a2)[which]
            pts = pts + [p + d * _unit(axis, 1) for p in pts[which:]]
        if all(_in_reach(p) for p in pts):
            break
    else:  # pragma: no cover - the box is large enough that this never happens
        raise RuntimeError("no layout in reach")
    if move is not None and platform and move[0] == 0 and z_top + move[1] < 0.01:
        move = (0, -move[1])  # a platform must not sink into the table: move it up instead
    return dict(n=n, platform=platform, z_top=z_top, a1=a1, s1=s1, a2=a2, s2=s2, l1=l1, l2=l2,
                c=[_round3(c1), _round3(c2), _round3(c3)], move=move)


def _pt(p) -> tuple[float, float, float]:
    return tuple(float(v) for v in p)


def _geoms(L: dict, rng: np.random.Generator) -> tuple[list[_Box], list[ContactTruth], list[str]]:
    """Boxes, truth per contact, and the names of the support and what stands on it."""
    n, z, a1, s1, a2, s2 = L["n"], L["z_top"], L["a1"], L["s1"], L["a2"], L["s2"]
    c1, c2, c3 = L["c"]
    move = L["move"]
    d_move = move[1] if move else 0.0
    boxes, truth = [], []
    support = "platform" if L["platform"] else "table"
    truth.append(ContactTruth(support, support, 2, -1, _r(z + R_TIP), _pt(c1)))
    on_support: list[_Box] = []
    wall_face = _r(c2[a1] + s1 * R_TIP)
    stop_face = _r(c3[a2] + s2 * R_TIP)
    if n >= 2:
        # The wall runs along a2 past both ends of the slide (and past a moved stop), on the support.
        ends = [c2[a2] - 0.08 * s2]
        ends.append((stop_face + s2 * (THICK + 0.06 + abs(d_move))) if n == 3 else c2[a2] + s2 * 0.12)
        lo, hi = np.zeros(3), np.zeros(3)
        lo[a1], hi[a1] = sorted([wall_face, wall_face + s1 * THICK])
        lo[a2], hi[a2] = sorted(ends)
        lo[2], hi[2] = z, z + WALL_H
        on_support.append(_box("wall", lo, hi, _r(rng.uniform(*MU_WALL)), "0.55 0.6 0.7 1"))
        truth.append(ContactTruth("wall", "wall", a1, s1, _r(wall_face - s1 * R_TIP), _pt(c2)))
    if n >= 3:
        # The stop stands against the wall's face and blocks the slide along a2.
        lo, hi = np.zeros(3), np.zeros(3)
        lo[a1], hi[a1] = sorted([wall_face, wall_face - s1 * 0.12])
        lo[a2], hi[a2] = sorted([stop_face, stop_face + s2 * THICK])
        lo[2], hi[2] = z, z + STOP_H
        on_support.append(_box("stop", lo, hi, _r(rng.uniform(*MU_STOP)), "0.75 0.35 0.3 1"))
        truth.append(ContactTruth("stop", "stop", a2, s2, _r(stop_face - s2 * R_TIP), _pt(c3)))
    table = _Box("table", (0.45, 0.0, -0.02), (0.6, 0.6, 0.02), _r(rng.uniform(*MU_SUPPORT)), "0.62 0.5 0.38 1")
    boxes.append(table)
    if L["platform"]:
        # Covers every point of the task (and a moved wall) with a margin of 8 cm.
        pts = np.array([c1, c2, c3][:n])
        m = 0.08 + abs(d_move) + THICK
        lo = [pts[:, 0].min() - m, pts[:, 1].min() - m, 0.0]
        hi = [pts[:, 0].max() + m, pts[:, 1].max() + m, z]
        boxes.append(_box("platform", lo, hi, _r(rng.uniform(*MU_SUPPORT)), "0.5 0.55 0.45 1"))
    boxes.extend(on_support)
    by_name = {b.name: b for b in boxes}
    for t in truth:  # the written boxes must give the same faces
        b = by_name[t.surface]
        assert abs((b.pos[t.axis] - t.sign * b.size[t.axis]) - (t.coordinate_m + t.sign * R_TIP)) < 1e-9
    return boxes, truth, [support] + [b.name for b in on_support]


def _moves(L: dict, truth: list[ContactTruth], moving_with: list[str]) -> list[dict]:
    """[[move]] tables: the moved surface and everything that stands on / against it."""
    if L["move"] is None:
        return []
    which, d = L["move"]
    t = truth[which]
    shift = [0.0, 0.0, 0.0]
    shift[t.axis] = _r(d)
    # Support: the walls on it move too. Wall: the stop against it moves too. Stop: alone.
    geoms = moving_with[which:] if which < 2 else ["stop"]
    return [{"after_trial": MOVE_AFTER_TRIAL, "geom": g, "shift_m": list(shift)} for g in geoms]


# ----------------------------------------------------------------------------- the task
def _guess(rng: np.random.Generator, t: ContactTruth, p_true: np.ndarray) -> tuple[list, list]:
    """(guess, std): 2-12 cm off the truth in a random direction, at most 2.5 sigma (Mahalanobis)
    so the truth lies inside the initial 95 % region, as a calibrated planner's guess would."""
    std = np.array([_r(rng.uniform(0.03, 0.08)) for _ in range(3)])
    for _ in range(1000):
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        if abs(u[t.axis]) < 0.5:  # mostly off along the approach axis: short of or beyond
            continue
        d = rng.uniform(0.02, 0.12)
        d = min(d, 2.5 / float(np.linalg.norm(u / std)))
        g = _round3(p_true + d * u)
        if d >= 0.02 and -0.1 <= g[2] <= 1.0:
            return g.tolist(), std.tolist()
    raise RuntimeError("no guess")  # pragma: no cover


def _task_dict(seed: int, L: dict, truth: list[ContactTruth], moves: list[dict], rng) -> dict:
    n, a1, s1, a2, s2 = L["n"], L["a1"], L["s1"], L["a2"], L["s2"]
    c = L["c"]
    up = _r(rng.uniform(0.15, 0.25))
    start = _round3(c[0] + [0, 0, up])
    ax = [AXIS_NAMES[a1], AXIS_NAMES[a2]]

    def dur(a, b) -> float:  # peak min-jerk speed ~0.15-0.2 m/s, like the built-ins
        return _r(0.8 + float(np.linalg.norm(np.asarray(b) - a)) / 0.12)

    segs, prev = [], start
    end = _round3(c[0] - [0, 0, OVERSHOOT_M])
    segs.append({"position_m": end.tolist(), "duration_s": dur(prev, end), "contact": truth[0].name})
    force = np.array([0.0, 0.0, -PRESS_N])
    axes = ["z"]
    prev = end
    if n >= 2:
        end = c[1].copy()
        end[a1] = _r(end[a1] + s1 * OVERSHOOT_M)
        end[2] = c[0][2]
        segs.append({"position_m": end.tolist(), "duration_s": dur(prev, end), "force_axes": list(axes),
                     "force_n": force.tolist(), "contact": "wall"})
        force[a1] = s1 * PRESS_N
        axes = [ax[0], "z"]
        prev = end
    if n >= 3:
        end = prev.copy()
        end[a2] = _r(c[2][a2] + s2 * (OVERSHOOT_M + 0.005))
        segs.append({"position_m": end.tolist(), "duration_s": dur(prev, end),
                     "force_axes": sorted(axes), "force_n": force.tolist(), "contact": "stop"})
        force[a2] = s2 * PRESS_N
        axes = [ax[0], ax[1], "z"]
        prev = end
    segs.append({"position_m": prev.tolist(), "duration_s": 0.5, "force_axes": sorted(axes), "force_n": force.tolist()})
    contacts = []
    for i, t in enumerate(truth):
        guess, std = _guess(rng, t, np.array(t.point_m))
        contacts.append({"name": t.name, "surface": t.surface, "guess_m": guess, "std_m": std,
                         "target_force_n": round(float(rng.uniform(4.0, 15.0)), 1),
                         "approach_velocity_mps": round(float(rng.uniform(0.03, 0.06)), 3), "beta": 0.003})
    # Long enough for the cautious baseline (the whole path at the slowest approach velocity).
    length = sum(float(np.linalg.norm(np.asarray(b["position_m"]) - a)) for a, b in
                 zip([start] + [s["position_m"] for s in segs[:-1]], segs))
    v = min(ct["approach_velocity_mps"] for ct in contacts)
    timeout = float(max(30, 10 * math.ceil((length / v + 15) / 10)))
    d = {"name": f"generated_{seed}", "environment": f"generated_{seed}.xml", "seed": seed,
         "start_position_m": start.tolist(), "controller": {"timeout_s": timeout},
         "segment": segs, "contact": contacts}
    if moves:
        d["move"] = moves
    return d


def _header(seed: int, truth: list[ContactTruth], moves: list[dict]) -> str:
    lines = [f"# generated_{seed}: a task made by cc_viz.task.generate (seed {seed}); geometry in generated_{seed}.xml.",
             "# True tip-centre coordinate of each contact along its approach axis:"]
    for t in truth:
        lines.append(f"#   {t.name}: {'+' if t.sign > 0 else '-'}{AXIS_NAMES[t.axis]} approach, "
                     f"{AXIS_NAMES[t.axis]} = {t.coordinate_m:.4f} m")
    for m in moves:
        lines.append(f"# After trial {m['after_trial']} the geom {m['geom']!r} moves by {m['shift_m']} m "
                     "(the framework is not told).")
    return "\n".join(lines)


def generate(seed: int) -> Generated:
    """The generated task of this seed (deterministic, no simulation; ~10 ms after the first)."""
    if not isinstance(seed, int) or seed < 0:
        raise ValueError(f"seed must be an integer >= 0, got {seed!r}")
    rng = np.random.default_rng([seed, 14])  # 14: the issue that asked for it; decorrelates from noise seeds
    L = _layout(rng)
    boxes, truth, moving_with = _geoms(L, rng)
    moves = _moves(L, truth, moving_with)
    d = _task_dict(seed, L, truth, moves, rng)
    toml, mjcf = _toml(d, _header(seed, truth, moves)), _mjcf(seed, boxes)
    path = _write_files(_cache_dir(toml + mjcf), f"generated_{seed}", toml, mjcf)
    return Generated(seed=seed, task=load_task(path), toml=toml, mjcf=mjcf, truth=tuple(truth))


