"""The changing-contact task family (no physics): determinism, the truth against the MJCF's
own geometry (slanted faces included), the family's ranges and kinds, releases and re-touches,
reach, and the benchmark's judge along each contact's true normal."""

from __future__ import annotations

import functools
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from cc_viz.model import rotations
from cc_viz.model.reach import REACH_TOL, reach_error
from cc_viz.model.robot import TIP_RADIUS_M
from cc_viz.task import changing, families
from cc_viz.task.generated import ContactTruth

from unit.test_generator import bench, perfect_summary  # (tests/ is on sys.path: conftest)

SEEDS = range(120)


@functools.cache
def gen(seed: int):
    return changing.generate(seed)


def faces(mjcf: str) -> dict[str, tuple[np.ndarray, float, float, float | None]]:
    """Parsed ourselves: geom name -> (top face unit normal, n . p of the top face, friction, solref time)."""
    out = {}
    for g in ET.fromstring(mjcf).iter("geom"):
        if g.get("type") != "box":
            continue
        pos, size = np.array(g.get("pos").split(), float), np.array(g.get("size").split(), float)
        R = rotations.quat_to_matrix(np.array(g.get("quat").split(), float)) if g.get("quat") else np.eye(3)
        n = R[:, 2]
        solref = g.get("solref")
        out[g.get("name")] = (n, float(n @ (pos + size[2] * n)), float(g.get("friction").split()[0]),
                              None if solref is None else float(solref.split()[0]))
    return out


def test_deterministic_and_distinct_from_the_axis_family():
    a, b = changing.generate(5), changing.generate(5)
    assert a.toml == b.toml and a.mjcf == b.mjcf and a.truth == b.truth and a.task == b.task
    assert changing.generate(6).toml != a.toml
    assert a.task.name == "changing_5" and families.generate(5, "axis").task.name == "generated_5"
    assert families.generate(5, "changing").toml == a.toml
    with pytest.raises(ValueError, match="family must be one of axis, changing"):
        families.generate(5, "ramps")


@pytest.mark.parametrize("seed", SEEDS)
def test_truth_is_the_touch_plane_of_the_written_surface(seed):
    """Each contact's truth lies on its surface's top face offset by the tip radius along the
    face's normal, and that normal is the truth's (and the task file's, for a slanted face)."""
    g = gen(seed)
    geo = faces(g.mjcf)
    by_name = {c.name: c for c in g.task.contacts}
    for t in g.truth:
        n, d, _, _ = geo[t.surface]
        np.testing.assert_allclose(t.normal, n, atol=2e-6)
        assert abs(float(n @ np.array(t.point_m)) - (d + TIP_RADIUS_M)) < 2e-4
        c = by_name[t.name]
        np.testing.assert_allclose(c.normal, n, atol=2e-6)  # the task file says its surface's normal
        assert c.surface == t.surface
        # The guess: 2-12 cm off, inside 2.5 sigma.
        off = np.array(c.guess_m) - t.point_m
        assert 0.019 <= np.linalg.norm(off) <= 0.121
        assert np.linalg.norm(off / np.array(c.std_m)) <= 2.5 + 0.01  # (the guess is rounded to 0.1 mm)


def test_the_family_covers_what_it_says():
    kinds = {"ramp": 0, "platform": 0, "table": 0, "retouch": 0, "final lift": 0, "slide": 0, "tilted": 0,
             "turning": 0, "off-normal approach": 0, "stiff": 0, "soft": 0, "rough": 0, "moved": 0}
    tilts, slopes, mus = [], [], []
    for s in SEEDS:
        g = gen(s)
        geo = faces(g.mjcf)
        surface = g.truth[0].surface
        n, _, mu, solref = geo[surface]
        mus.append(mu)
        kinds[surface if surface in ("ramp", "platform") else "table"] += 1
        if surface == "ramp":
            slopes.append(math.degrees(math.acos(n[2])))
        kinds["retouch"] += len(g.truth) == 2
        kinds["final lift"] += bool(g.task.segments[-1].release)
        kinds["slide"] += any(seg.contact is None and not seg.release and seg.duration_s != changing.HOLD_S
                              for seg in g.task.segments[:2])
        quats = {tuple(q) for q in g.task.orientations()} | {tuple(g.task.orientation_wxyz)}
        kinds["turning"] += len(quats) > 1
        R = g.task.rotation
        tilt = math.degrees(math.acos(np.clip(-R[2, 2], -1, 1)))  # the tool's axis from straight down
        tilts.append(tilt)
        kinds["tilted"] += tilt > 5
        first = g.task.segments[0]
        approach = np.array(first.position_m) - g.task.start_position_m
        kinds["off-normal approach"] += float(-approach @ n) / np.linalg.norm(approach) < math.cos(math.radians(3))
        kinds["stiff"] += solref == 0.004
        kinds["soft"] += solref == 0.05
        kinds["rough"] += mu >= 0.8
        kinds["moved"] += g.moved
    assert all(k >= 5 for k in kinds.values()), kinds
    assert 10 - 1e-6 <= min(slopes) and max(slopes) <= 40 + 1e-6 and max(slopes) > 35
    assert max(tilts) <= 35.0 + 1e-3 and max(tilts) > 30
    assert 0.1 <= min(mus) and max(mus) <= 1.0 and max(mus) > 0.95


@pytest.mark.parametrize("seed", range(0, 120, 3))
def test_releases_and_retouches_and_reach(seed):
    """A re-touch releases the first contact before approaching the second, on the same
    surface; a final lift releases the last; every waypoint is in reach with its orientation."""
    g = gen(seed)
    segs = g.task.segments
    names = [c.name for c in g.task.contacts]
    ends = [i for i, s in enumerate(segs) if s.contact]
    assert [segs[i].contact for i in ends] == names
    if len(names) == 2:
        release = next(i for i, s in enumerate(segs) if s.release)
        assert segs[release].release == ("first",) and ends[0] < release < ends[1]
        assert g.truth[0].surface == g.truth[1].surface
        assert np.linalg.norm(np.subtract(g.truth[1].point_m, g.truth[0].point_m)) > 0.05
    if segs[-1].release:
        assert segs[-1].release == (names[-1],)
    for s, q in zip(segs, g.task.orientations()):
        assert reach_error(s.position_m, q) < 10 * REACH_TOL


def test_judge_measures_along_the_true_normal():
    """A detection 8 mm off along a slanted normal fails at 1 cm only when it is off along that
    normal: the same 12 mm along the face passes."""
    b = bench()
    seed = next(s for s in SEEDS if gen(s).truth[0].surface == "ramp" and not gen(s).moved)
    g = gen(seed)
    assert b.evaluate(perfect_summary(g, 3), g)["success"]
    t = g.truth[0]
    along_face = np.cross(t.normal, [0.0, 0.0, 1.0])
    along_face /= np.linalg.norm(along_face)
    s = perfect_summary(g, 3)
    s["trials"][1]["contacts"][0]["measured_position_m"] = list(np.add(t.point_m, 0.012 * along_face))
    assert b.evaluate(s, g)["success"]
    s["trials"][1]["contacts"][0]["measured_position_m"] = list(np.add(t.point_m, 0.012 * t.normal))
    assert "position > 1 cm off (ramp)" in b.evaluate(s, g)["causes"]
    # The truth's error is signed along the normal (+: on the tool's side), also for axis contacts.
    assert t.error_m(np.add(t.point_m, 0.003 * t.normal)) == pytest.approx(0.003)
    down = ContactTruth("table", "table", 2, -1, 0.015, (0.4, 0.0, 0.015))
    assert down.error_m([0.4, 0.1, 0.02]) == pytest.approx(0.005)


def test_every_seed_gives_a_valid_task():
    """Seeds past the ones tested above: each is validated as a task file (reach included), or
    drawn again inside the generator; never an exception (seed 145 once had an overshoot out of reach)."""
    for s in range(120, 300):
        assert changing.generate(s).task.name == f"changing_{s}"
