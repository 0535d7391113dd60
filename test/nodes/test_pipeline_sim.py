"""The deployed pipeline on the simulated robot: sim_bridge + stats_server + policy as separate processes."""

import numpy as np
import pytest

from test_policy import SAMPLE, diagnostics_of

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)


def launch_pipeline(launch, checkpoint, camera_size: int, camera_rate_hz: float) -> None:
    """stats_server (the sample q(C)), policy on sim time, and the sim bridge with press_button, seed 3."""
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "use_sim_time:=true")
    launch("sim_bridge.node", "-p", "task:=press_button", "-p", "seed:=3", "-p", f"camera_width:={camera_size}",
           "-p", f"camera_height:={camera_size}", "-p", f"camera_rate_hz:={camera_rate_hz}")


def test_policy_drives_the_simulated_arms_under_the_served_statistics(launch, probe, checkpoint):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction
    from sensor_msgs.msg import Image, JointState
    from std_msgs.msg import Float64

    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    fingerprint = NormStats.load(SAMPLE).fingerprint
    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    states = probe.collect(JointState, "right/joint_states_single", qos.STATE)
    commands = probe.collect(JointState, "right/joint_ctrl_single", qos.COMMAND)
    images = probe.collect(Image, "cam_head/color/image_raw", qos.IMAGE)
    scores = probe.collect(Float64, "sim/score", qos.LATCHED)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    launch_pipeline(launch, checkpoint, camera_size=96, camera_rate_hz=10.0)
    # commands travel on their own topic: wait for them too instead of assuming they arrive with the actions
    probe.spin_until(lambda: len(actions) >= 45 and len(commands) >= 45 and len(states) >= 200 and images, 60,
                     "45 policy actions and joint commands, 200 joint states and an image from the simulator")
    assert {a.stats_fingerprint for a in actions} == {fingerprint}
    e = load_embodiment()
    sent = np.array([[m.position[list(m.name).index(n)] for n in e.arm_joint_names] for m in commands])
    assert len(sent) >= 45
    assert np.all(sent >= e.lower_limits[7:] - 1e-12) and np.all(sent <= e.upper_limits[7:] + 1e-12)
    # the arm really moved where the policy sent it (the simulated driver tracks the commands)
    first = np.array(states[0].position[:6])
    last = np.array(states[-1].position[:6])
    assert np.abs(last - first).max() > 1e-3
    stamps = np.array([s.header.stamp.sec + s.header.stamp.nanosec * 1e-9 for s in states[-100:]])
    # 200 Hz of sim time: stamps on the 5 ms grid, mostly consecutive (the probe's 10-deep queue may drop a state
    # when the machine is loaded; that is the QoS's choice, not the bridge's rate)
    steps = np.diff(stamps) / 0.005
    assert np.allclose(steps, np.round(steps), atol=2e-4) and np.all(np.round(steps) >= 1), steps
    assert np.median(np.round(steps)) == 1 and np.mean(np.round(steps) == 1) > 0.8, steps
    assert images and (images[-1].width, images[-1].height, images[-1].encoding) == (96, 96, "rgb8")
    probe.spin_until(lambda: scores, 10, "sim/score")
    assert 0.0 <= scores[-1].data <= 100.0
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: s.message == "acting" or "outside" in s.message)
    assert kv["fingerprint"] == fingerprint and int(kv["ticks"]) > 0


def test_a_policy_with_an_image_encoder_acts_on_the_simulated_cameras(launch, probe, vision_checkpoint):
    """The deployable policy's image option through the real pipeline: the node subscribes to the cameras the
    checkpoint sees (no `cameras` parameter given) and acts on the sim bridge's frames, resized to 32 px."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos

    fingerprint = NormStats.load(SAMPLE).fingerprint
    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    launch_pipeline(launch, vision_checkpoint, camera_size=64, camera_rate_hz=15.0)
    probe.spin_until(lambda: len(actions) >= 20, 90, "20 actions from the policy with an image encoder")
    assert {a.stats_fingerprint for a in actions} == {fingerprint}
    assert all(np.all(np.isfinite(a.values)) for a in actions)
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: s.message == "acting" or "outside" in s.message)
    assert kv["fingerprint"] == fingerprint
