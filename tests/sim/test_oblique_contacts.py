"""Contacts met off their surface's normal (issue 27): a diagonal descent onto a table whose task
gives no normal takes the table's top as its normal (the face it enters, not the face most against
the motion), and a glancing touch of a 35 degree ramp, 64 degrees off its normal, keeps its first
touch while the tool slides on along the ramp, so its impact force is measured; and a wall the arm
itself runs into (not the tool) is named in the trial's status."""

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task

TABLE = ('<geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="{mu} 0.005 0.0001"'
         ' {solref}/>')
RAMP35 = '<geom name="ramp" type="box" pos="0.5 0 0.05" euler="0 35 0" size="0.1 0.1 0.02"/>'
RAMP35_NORMAL = [0.573576, 0.0, 0.819152]
TALL_WALL = '<geom name="wall" type="box" pos="0.5 0.27 0.15" size="0.3 0.02 0.15"/>'  # face at y = 0.25


def _task(tmp_path, geoms: str, start, approach_to, then_to, surface: str, contact: str,
          orientation=(0.0, 1.0, 0.0, 0.0)):
    """A task of one contact on ``surface``: from ``start`` down to ``approach_to`` (the approach,
    2 s), then to ``then_to`` (1 s); ``contact``: the rest of its [[contact]] table."""
    (tmp_path / "env.xml").write_text(f'<mujoco><worldbody><frame name="robot_base" pos="0 0 0"/>{geoms}'
                                      '</worldbody></mujoco>')
    (tmp_path / "task.toml").write_text(f'''name = "oblique"
environment = "env.xml"
seed = 0
start_position_m = {list(start)}
orientation_wxyz = {list(orientation)}
[[segment]]
position_m = {list(approach_to)}
duration_s = 2.0
contact = "c"
[[segment]]
position_m = {list(then_to)}
duration_s = 1.0
[[contact]]
name = "c"
surface = "{surface}"
std_m = [0.03, 0.03, 0.03]
{contact}''')
    return load_task(tmp_path / "task.toml")


def test_a_diagonal_descent_onto_a_table_is_pressed_and_held_along_the_tables_top(tmp_path):
    # 10 cm along -x, 8 along -y and 8.5 down: the old rule took the table's +x side as the
    # normal, read the impact and the hold along x, and every trial ended "hold short ... 6.3 cm off".
    task = _task(tmp_path, TABLE.format(mu=1.0, solref='solref="0.004 1"'), (0.45, 0.18, 0.08),
                 (0.35, 0.10, -0.005), (0.35, 0.10, 0.015), "table",
                 "guess_m = [0.375, 0.12, 0.04]\ntarget_force_n = 10.0\napproach_velocity_mps = 0.02\nbeta = 0.001\n")
    r = Experiment(task).run_trial()
    assert r.status == "ok", r.status
    c = r.contacts[0]
    np.testing.assert_allclose(c.normal, [0.0, 0.0, 1.0], atol=1e-12)
    assert c.hold_force_n == pytest.approx(5.0, abs=1.0)      # the press, along the table's normal
    assert abs(c.hold_error_m) < 0.005


def test_a_glancing_touch_keeps_its_impact(tmp_path):
    # The path meets the ramp 64 degrees off its normal; the tool slides on along the ramp at
    # ~3 N. The touch used to be dropped after 5 mm of travel along the path and its force taken
    # into the baseline: trials 2-4 read 0.2-0.7 N at 0.054-0.070 m/s.
    task = _task(tmp_path, TABLE.format(mu=0.3, solref="") + RAMP35, (0.42, 0.0, 0.22), (0.5086, 0.0, 0.0623),
                 (0.561, 0.0, 0.05), "ramp", f"guess_m = [0.51, 0.0, 0.10]\nnormal = {RAMP35_NORMAL}\n"
                 "target_force_n = 6.0\napproach_velocity_mps = 0.04\nbeta = 0.003\n",
                 orientation=(0.0, 0.965926, 0.0, -0.258819))
    records = Experiment(task).run(4)
    impacts = [r.contacts[0].impact_force_n for r in records]
    for r in records:
        assert r.status == "ok", r.status
        assert r.contacts[0].detected and r.contacts[0].surface == "ramp"
    assert min(impacts) > 1.2, impacts
    assert impacts[-1] > impacts[0], impacts                 # faster approaches, harder touches


@pytest.mark.parametrize("tilted", [False, True])
def test_a_wall_the_arm_runs_into_is_named_in_the_status(tmp_path, tilted):
    # Sideways onto a 30 cm wall with the tool upright, the wrist (12 cm above the tip) meets
    # the wall with the tip 3.7 cm short: the F/T sensor feels nothing and the contact is "missed".
    # Tilted 30 degrees towards the wall, the tip reaches it.
    task = _task(tmp_path, TABLE.format(mu=0.3, solref="") + TALL_WALL, (0.40, 0.10, 0.15), (0.40, 0.255, 0.15),
                 (0.40, 0.235, 0.15), "wall", "guess_m = [0.40, 0.21, 0.15]\ntarget_force_n = 7.0\n"
                 "approach_velocity_mps = 0.04\nbeta = 0.004\n",
                 orientation=(-0.258819, 0.965926, 0.0, 0.0) if tilted else (0.0, 1.0, 0.0, 0.0))
    r = Experiment(task).run_trial()
    if tilted:
        assert r.status == "ok", r.status
        assert r.contacts[0].surface == "wall"
    else:
        assert r.status.startswith("missed: contact 'c' not found"), r.status
        assert r.status.endswith("; the arm touches the environment: panda_link7 on 'wall'"), r.status
