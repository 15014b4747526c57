"""Environment files that cannot be used give a SceneError naming the file and the problem."""

import pytest

from cc_viz.model import scene


def test_malformed_xml_names_the_file(tmp_path):
    bad = tmp_path / "broken.xml"
    bad.write_text("<mujoco><worldbody><geom name='table' type='box' size='1 1 1'></worldbody>")
    with pytest.raises(scene.SceneError, match=r"broken\.xml: not a valid MJCF file"):
        scene.load_scene(bad)


def test_missing_table_names_the_geom(tmp_path):
    bad = tmp_path / "no_table.xml"
    bad.write_text("<mujoco><worldbody><geom name='desk' type='box' size='1 1 0.1'/></worldbody></mujoco>")
    with pytest.raises(scene.SceneError, match=r"no_table\.xml: missing required geom\(s\) \['table'\]"):
        scene.load_scene(bad)


def test_missing_task_geom_is_named():
    with pytest.raises(scene.SceneError, match=r"table\.xml: missing required geom\(s\) \['wall'\]"):
        scene.load_scene("table.xml", ("wall",))


def test_missing_file():
    with pytest.raises(scene.SceneError, match=r"nowhere\.xml: environment file not found"):
        scene.load_scene("nowhere.xml")


def test_reserved_names_are_refused(tmp_path):
    bad = tmp_path / "clash.xml"
    bad.write_text("<mujoco><worldbody><geom name='table' type='box' size='1 1 0.1'/>"
                   "<geom name='robot/x' type='sphere' size='0.1'/></worldbody></mujoco>")
    with pytest.raises(scene.SceneError, match=r"clash\.xml: geom names starting with 'robot/'"):
        scene.load_scene(bad)
