"""The names on the wire (fan_ros.core.interfaces), written out by hand: what a robot's drivers, cameras and a
perception stack must publish and subscribe, so a renamed topic fails here and not on the robot."""

from __future__ import annotations

import pytest

from fan_ros.core import interfaces as i


def test_per_namespace_topics_are_the_interface_table_s():
    assert i.joint_states_topic("left") == "left/joint_states_single"
    assert i.joint_command_topic("right") == "right/joint_ctrl_single"
    assert i.camera_image_topic("cam_front") == "cam_front/color/image_raw"
    assert i.object_pose_topic("button") == "perception/button/pose"
    assert i.tcp_pose_topic("left") == "left/tcp_pose"
    assert i.joint_states_topic.leaf == "joint_states_single"  # what a driver in namespace <arm> publishes


def test_fixed_names_are_the_interface_table_s():
    assert (i.TELEOP_ACTION_TOPIC, i.POLICY_ACTION_TOPIC, i.NORMALIZED_ACTION_TOPIC) == (
        "teleop/action", "fan/action", "fan/action_normalized")
    assert (i.NORM_STATS_TOPIC, i.NORM_STATS_SERVICE, i.DIAGNOSTICS_TOPIC, i.CLOCK_TOPIC) == (
        "fan/norm_stats", "fan/get_norm_stats", "diagnostics", "/clock")
    assert [i.CALIBRATE_START_SERVICE, i.CALIBRATE_STOP_SERVICE, i.CALIBRATE_MARK_SERVICE, i.CALIBRATE_FREEZE_SERVICE] == [
        "calibrate/start_trajectory", "calibrate/stop_trajectory", "calibrate/mark_item", "calibrate/freeze"]
    assert (i.PERCEPTION_FRAME, i.BAG_METADATA_NAME) == ("world", "fan_ros")


def test_every_exported_name_exists_and_is_a_string_or_a_topic_maker():
    for name in i.__all__:
        value = getattr(i, name)
        assert isinstance(value, (str, i.NamespacedTopic)) or value is i.NamespacedTopic, name
    with pytest.raises(TypeError):
        i.joint_states_topic()  # the arm is required
