"""Contacts met off their surface's normal (issue 27): a diagonal descent onto a table whose task
gives no normal takes the table's top as its normal (the face it enters, not the face most against
the motion), and a glancing touch of a 35 degree ramp, 64 degrees off its normal, keeps its first
touch while the tool slides on along the ramp, so its impact force is measured."""

import numpy as np
import pytest

from cc_viz.learning.experiment import Experiment
from cc_viz.task.load import load_task

TABLE = ('<geom name="table" type="box" pos="0.45 0 -0.02" size="0.6 0.6 0.02" friction="{mu} 0.005 0.0001"'
         ' {solref}/>')
RAMP35 = '<geom name="ramp" type="box" pos="0.5 0 0.05" euler="0 35 0" size="0.1 0.1 0.02"/>'
RAMP35_NORMAL = [0.573576, 0.0, 0.819152]


def _task(tmp_path, geoms: str, body: str):
    (tmp_path / "env.xml").write_text(f'<mujoco><worldbody><frame name="robot_base" pos="0 0 0"/>{geoms}'
                                      '</worldbody></mujoco>')
    (tmp_path / "task.toml").write_text('name = "oblique"\nenvironment = "env.xml"\nseed = 0\n' + body)
    return load_task(tmp_path / "task.toml")


def test_a_diagonal_descent_onto_a_table_is_pressed_and_held_along_the_tables_top(tmp_path):
    # 10 cm along -x, 8 along -y, 8.5 down: the old rule took the table's +x side as the normal,
    # read the impact and the hold along x, and every trial ended "hold short ... 6.3 cm off".
    task = _task(tmp_path, TABLE.format(mu=1.0, solref='solref="0.004 1"'), '''
start_position_m = [0.45, 0.18, 0.08]
[[segment]]
position_m = [0.35, 0.10, -0.005]
duration_s = 2.0
contact = "table"
[[segment]]
position_m = [0.35, 0.10, 0.015]
duration_s = 0.6
[[contact]]
name = "table"
surface = "table"
guess_m = [0.375, 0.12, 0.04]
std_m = [0.03, 0.03, 0.03]
target_force_n = 10.0
approach_velocity_mps = 0.02
beta = 0.001
''')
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
    task = _task(tmp_path, TABLE.format(mu=0.3, solref="") + RAMP35, f'''
start_position_m = [0.42, 0.0, 0.22]
orientation_wxyz = [0.0, 0.965926, 0.0, -0.258819]
[[segment]]
position_m = [0.5086, 0.0, 0.0623]
duration_s = 2.0
contact = "ramp"
[[segment]]
position_m = [0.561, 0.0, 0.05]
duration_s = 1.0
[[contact]]
name = "ramp"
surface = "ramp"
guess_m = [0.51, 0.0, 0.10]
std_m = [0.03, 0.03, 0.03]
normal = {RAMP35_NORMAL}
target_force_n = 6.0
approach_velocity_mps = 0.04
beta = 0.003
''')
    records = Experiment(task).run(4)
    impacts = [r.contacts[0].impact_force_n for r in records]
    for r in records:
        assert r.status == "ok", r.status
        assert r.contacts[0].detected and r.contacts[0].surface == "ramp"
    assert min(impacts) > 1.2, impacts
    assert impacts[-1] > impacts[0], impacts                 # faster approaches, harder touches
