"""A scene without (or with a broken) channel block gets one clear error naming every problem."""

from __future__ import annotations

import re

import pytest

from empbench.contract.scene import Scene, SceneError
from empbench.contract.spec import ChannelSpecError
from empbench.sim.scenes import builtin_xml_path, load_scene

BARE = """<mujoco><worldbody><body><joint name="h" type="hinge"/><geom size=".1" mass="1"/></body></worldbody>
<actuator><motor joint="h"/></actuator></mujoco>"""


def pendulum_xml() -> str:
    return builtin_xml_path("pendulum").read_text()


def test_missing_channel_block_lists_every_missing_field():
    with pytest.raises(ChannelSpecError) as err:
        Scene.from_xml_string(BARE, name="bare")
    msg = str(err.value)
    for field in ("control_dt", "horizon", "noise_std", "power", "state", "grid_shape", "reset_low", "start"):
        assert f"empbench:{field}" in msg
    assert "<custom>" in msg and "pendulum.xml" in msg


def test_inconsistent_fields_are_all_reported():
    xml = pendulum_xml().replace('name="empbench:grid_low" data="-3.141592653589793 -8"',
                                 'name="empbench:grid_low" data="-3.14"')
    xml = xml.replace('name="empbench:noise_std" data="0.05"', 'name="empbench:noise_std" data="0"')
    xml = xml.replace('data="hinge.pos hinge.vel"', 'data="hinge.pos hinje.vel"')
    with pytest.raises(ChannelSpecError) as err:
        Scene.from_xml_string(xml, name="broken")
    msg = str(err.value)
    assert "grid_low needs 2" in msg and "noise_std" in msg and "hinje.vel" in msg and "'hinge'" in msg


def test_control_dt_must_be_a_multiple_of_the_timestep():
    xml = pendulum_xml().replace('name="empbench:control_dt" data="0.1"', 'name="empbench:control_dt" data="0.105"')
    with pytest.raises(ChannelSpecError, match="multiple of <option timestep"):
        Scene.from_xml_string(xml, name="dt")


def test_action_bounds_outside_ctrlrange_are_rejected():
    xml = pendulum_xml().replace('name="empbench:action_high" data="1"', 'name="empbench:action_high" data="3"')
    with pytest.raises(ChannelSpecError, match="outside its ctrlrange"):
        Scene.from_xml_string(xml, name="bounds")


def test_scene_without_actuator_is_rejected():
    xml = re.sub(r"<actuator>.*?</actuator>", "", pendulum_xml(), flags=re.S)
    with pytest.raises(ChannelSpecError, match="no actuator"):
        Scene.from_xml_string(xml, name="noact")


@pytest.mark.parametrize("text, match", [("", "empty"), ("this is not xml", "not a valid MuJoCo MJCF"),
                                         ("<mujoco><worldbody><geom bogus='1'/></worldbody></mujoco>",
                                          "not a valid MuJoCo MJCF")])
def test_unreadable_scene_files_name_the_file(tmp_path, text, match):
    path = tmp_path / "scene.xml"
    path.write_text(text)
    with pytest.raises(SceneError, match=match) as err:
        load_scene(str(path))
    if text:
        assert str(path) in str(err.value)


def test_missing_scene_file_names_the_path(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        load_scene(str(tmp_path / "nope.xml"))


def test_any_user_mjcf_with_a_channel_block_is_an_env(tmp_path, data_dir):
    scene = load_scene(str(data_dir / "point_mass.xml"))
    assert scene.nu == 2 and scene.state_dim == 4 and scene.grid().shape == (5, 4, 3, 1)
