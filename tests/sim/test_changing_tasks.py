"""The changing-contact family and the new example tasks in closed loop (small and fast): contacts
met on their own surface within 1 cm of the truth along its (slanted) normal, released where a
segment says, a surface's own contact stiffness in effect."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.model import robot
from cc_viz.model.scene import load_scene
from cc_viz.task import changing
from cc_viz.task.load import load_task, task_from_dict


def _seed(kind) -> int:
    """The first seed of the family with this kind (the generator is deterministic)."""
    return next(s for s in range(200) if kind(changing.generate(s)))


RAMP = _seed(lambda g: g.truth[0].surface == "ramp" and len(g.truth) == 1 and not g.moved
             and math.degrees(math.acos(g.truth[0].normal[2])) > 25)
RETOUCH = _seed(lambda g: len(g.truth) == 2 and g.task.segments[-1].release and not g.moved)


@pytest.mark.parametrize("seed", [RAMP, RETOUCH])
def test_family_contacts_met_along_their_true_normals(seed):
    g = changing.generate(seed)
    ex = Experiment(g.task)
    rec = ex.run_trial()
    assert rec.status == "ok", rec.status
    for res, t in zip(rec.contacts, g.truth):
        assert res.detected and res.surface == t.surface
        assert abs(t.error_m(res.measured_position_m)) < 0.01
        np.testing.assert_allclose(res.normal, t.normal, atol=1e-6)  # force control along the surface's normal
    if seed == RETOUCH:  # the first contact broken before the second was made, the last at the end
        first, second = rec.contacts
        assert first.time_s < first.released_s < second.time_s
        assert second.released_s > second.time_s


def test_a_surface_s_own_solref_replaces_the_tip_s_in_its_pair():
    sc = load_scene("steel_and_rubber.xml", ("steel", "rubber"))
    m = sc.model
    pair = {mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_PAIR, i): m.pair_solref[i].tolist() for i in range(m.npair)}
    assert pair["tip_steel"] == [0.004, 1.0] and pair["tip_rubber"] == [0.05, 1.0]
    assert pair["tip_table"] == list(robot.TIP_SOLREF)  # no solref of its own: the tip's


def test_steel_hits_harder_than_rubber_at_one_speed_and_each_learns_its_own_velocity():
    ex = Experiment(load_task("steel_and_rubber"))
    first = ex.run_trial()
    steel, rubber = first.contacts
    assert steel.approach_velocity_mps == rubber.approach_velocity_mps
    assert steel.impact_force_n > 3.0 * rubber.impact_force_n
    assert steel.released_s > steel.time_s
    ex.run(2)
    v = {c["name"]: c["next_approach_velocity_mps"] for c in ex.summary()["trials"][-1]["contacts"]}
    assert v["steel"] < 0.03 < 0.06 < v["rubber"]


def test_a_ramp_without_a_normal_presses_along_its_face_in_the_environment_file():
    """ramp.toml without its `normal`: the press follows the ramp's top face (the face the motion
    meets, from the MJCF), not the approach's world axis (+z, 20 deg off). The measured force's
    direction is recorded but lies in the friction cone: not used."""
    d = load_task("ramp").to_dict()
    true_n = np.array(d["contact"][0].pop("normal"))
    rec = Experiment(task_from_dict(d, "ramp without normal")).run_trial()
    res = rec.contacts[0]
    assert rec.status == "ok" and res.detected
    np.testing.assert_allclose(res.normal, true_n, atol=1e-5)
    assert math.degrees(math.acos(float(res.measured_normal @ true_n))) < 25.0
    flat = Experiment(load_task("three_contacts")).run_trial()
    assert [c.normal.tolist() for c in flat.contacts] == [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [-1.0, 0.0, 0.0]]
