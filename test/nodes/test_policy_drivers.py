"""The policy node reads and writes joints through a driver profile (config/drivers/): it acts on joint states in
Piper_ros main's naming (joint1..joint6, gripper) and in the no-aloha branch's (joint0..joint6), commanding in the
same naming, and holds with a named reason on joint states named as another profile's or as none."""

import numpy as np
import pytest

from conftest import ROOT
from test_policy import diagnostics_of, subscribe_all

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def start_policy(launch, checkpoint, *extra):
    return launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "stats_source:=file",
                  "-p", f"stats_file:={SAMPLE}", *extra)


@pytest.mark.parametrize("driver", ["piper_ros_main", "piper_ros_no_aloha"])
def test_the_policy_acts_on_each_drivers_joint_naming(launch, probe, follower, checkpoint, driver):
    from fan_ros.config import load_driver

    profile = load_driver(driver)
    follower.names = list(profile.names_for(follower.emb.arm_joint_names))  # the driver's states, and commands read so
    actions, diagnostics = subscribe_all(probe)
    commanded = []
    from sensor_msgs.msg import JointState

    from fan_ros.ros import qos

    probe.node.create_subscription(JointState, "right/joint_ctrl_single", lambda m: commanded.append(list(m.name)), qos.COMMAND)
    policy = start_policy(launch, checkpoint, "-p", f"driver:={driver}")
    probe.spin_until(lambda: len(actions) >= 20 and len(commanded) >= 20, 60, f"20 actions under {driver}'s naming")
    assert all(names == follower.names for names in commanded)  # commands named as the driver names its joints
    right = np.array(follower.commanded("right"))
    assert right.shape[1] == 7 and np.all(np.isfinite(right))
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: s.level == b"\x00")
    assert kv["acting"] == "True"
    assert policy.stop() == 0, policy.output()


@pytest.mark.parametrize("names, reason", [
    (["joint0", "joint1", "joint2", "joint3", "joint4", "joint5", "joint6"],
     "are driver profile 'piper_ros_no_aloha''s, and this node reads 'piper_ros_main'"),
    (["j1", "j2", "j3", "j4", "j5", "j6", "finger"], "match no driver profile"),
])
def test_joint_states_named_otherwise_hold_with_the_names_said(launch, probe, follower, checkpoint, names, reason):
    follower.names = names
    actions, diagnostics = subscribe_all(probe)
    start_policy(launch, checkpoint)  # the default profile, piper_ros_main
    status, _ = diagnostics_of(probe, diagnostics, predicate=lambda s: s.level == b"\x02" and reason in s.message,
                               what=f"a hold saying the joint names {reason}")
    assert str(names) in status.message
    if "no_aloha" in reason:
        assert "set its parameter driver:=piper_ros_no_aloha" in status.message
    assert actions == []
