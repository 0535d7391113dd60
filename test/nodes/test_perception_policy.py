"""The perception-fed policy in the live pipeline: the sim bridge publishes what a perception stack would (object
and tool-centre-point poses, PoseStamped in 'world', stamped with sim time), the checkpoint's observation spec
names what it needs, the policy node subscribes to exactly that, and missing, foreign-frame or stale perception
holds it. Then the pictures of the recorded rollout: `fan_ros bag video` and `fan_ros bag plot` on its bags."""

import json

import numpy as np
import pytest

from conftest import ROOT, run_fan_ros
from test_policy import SAMPLE, diagnostics_of

pytestmark = pytest.mark.slow  # (make test-fast skips it; make test and CI run it)

PERCEPTION = ["perception/button/pose", "left/tcp_pose", "right/tcp_pose"]


@pytest.fixture(scope="module")
def perception_checkpoint(tmp_path_factory):
    """A small context policy for press_button (`fan_ros sim demos` + `fan_ros train`) under the sample q(C)."""
    out = tmp_path_factory.mktemp("perception_policy")
    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "2", "-o", out, timeout=180)
    assert code == 0, err
    code, _, err = run_fan_ros("train", out / "press_button.mcap", "--stats", SAMPLE, "-o", out / "policy",
                               "--steps", "40", "--hidden", "32", "--layers", "1", "--chunk", "8", timeout=180)
    assert code == 0, err
    return out / "policy"


def test_the_checkpoint_names_the_perception_it_needs(perception_checkpoint):
    observation = json.loads((perception_checkpoint / "metadata.json").read_text())["model"]["observation"]
    assert observation["objects"] == ["button"] and observation["horizon_s"] == 5.5
    assert observation["context_dim"] == 59 and observation["cameras"] == []


def test_the_bridge_publishes_perception_in_the_world_frame_on_sim_time(launch, probe, world):
    from geometry_msgs.msg import PoseStamped
    from rclpy.qos import QoSProfile
    from sensor_msgs.msg import JointState

    from fan_ros.ros import qos

    # the probe keeps everything it is sent (qos.STATE's 10 deep, a loaded machine dropped joint states before the
    # test's spin took them); its own queue only: the bridge publishes with qos.STATE as always
    keep_all = QoSProfile(history=qos.STATE.history, depth=5000, reliability=qos.STATE.reliability)
    poses = {topic: probe.collect(PoseStamped, topic, keep_all) for topic in PERCEPTION}
    states = probe.collect(JointState, "right/joint_states_single", keep_all)
    launch("sim_bridge.node", "-p", "task:=press_button", "-p", "seed:=4", "-p", "camera_rate_hz:=0.0")
    probe.spin_until(lambda: all(len(p) >= 20 for p in poses.values()) and len(states) >= 100, 60,
                     "20 poses on each perception topic")
    # nothing else drives this bridge (a process started by hand in this ROS domain would move its arms)
    foreign = probe.node.count_publishers("right/joint_ctrl_single") + probe.node.count_publishers("left/joint_ctrl_single")
    assert foreign == 0, f"{foreign} publishers of joint commands in this test's ROS domain: another ROS graph shares it"
    for topic, received in poses.items():
        assert {m.header.frame_id for m in received} == {"world"}, topic
        stamps = np.array([m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in received])
        steps = np.round(np.diff(stamps) / 0.005)
        assert np.allclose(np.diff(stamps) / 0.005, steps, atol=2e-4), topic  # on the physics' 5 ms grid
        # objects at 30 Hz of sim time (ceil(k * 200 / 30): 6 or 7 steps apart), the tcp with every 200 Hz joint
        # state (a loaded machine may drop one from the probe's queue: then a multiple)
        assert np.median(steps) in ((6, 7) if topic.startswith("perception/") else (1,)), (topic, steps)
    # the button where the task put it for seed 4 (the world fixture resets the same task from the same seed)
    from sim_bridge.tasks import get_task

    get_task("press_button").reset(world, 4)
    expected = world.object_poses()["button"][0]
    got = poses["perception/button/pose"][-1].pose.position
    assert np.allclose([got.x, got.y, got.z], expected, atol=1e-3)
    # the tcp pose is the arm's forward kinematics of its joint state at that instant (encoder resolution aside):
    # every tcp pose whose joint state of the same stamp the probe has, and that is most of them (the bridge sends
    # both at every 200 Hz state; one the probe missed under load is skipped, not a failure, unless most are)
    tcps = poses["right/tcp_pose"]
    state_at = {(s.header.stamp.sec, s.header.stamp.nanosec): s for s in states}
    pairs = [(tcp, state_at[key]) for tcp in tcps if (key := (tcp.header.stamp.sec, tcp.header.stamp.nanosec)) in state_at]
    assert len(pairs) >= max(20, len(tcps) // 2), f"{len(pairs)} of {len(tcps)} tcp poses have a joint state of their stamp"
    measured = np.array([[t.pose.position.x, t.pose.position.y, t.pose.position.z] for t, _ in pairs])
    fk = world.forward_kinematics("right", np.array([s.position for _, s in pairs]))
    assert np.allclose(measured, fk, atol=1e-3), np.abs(measured - fk).max()


def test_the_policy_acts_on_perception_and_holds_without_it(launch, probe, perception_checkpoint, tmp_path):
    """The bridge without perception: the policy holds, naming the topic; poses in another frame are refused;
    poses in 'world' from the test (standing in for a perception stack) let it act; when they stop it holds."""
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction
    from geometry_msgs.msg import PoseStamped

    from fan_ros.ros import qos

    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={perception_checkpoint}", "-p", "use_sim_time:=true",
           "-p", "replan_every:=4")
    launch("sim_bridge.node", "-p", "task:=press_button", "-p", "seed:=2", "-p", "camera_rate_hz:=0.0",
           "-p", "perception_rate_hz:=0.0")
    status, _ = diagnostics_of(probe, diagnostics, 40, lambda s: "no perception on perception/button/pose" in s.message,
                               "a hold for missing perception")
    assert actions == []

    publishers = {t: probe.node.create_publisher(PoseStamped, t, qos.STATE) for t in PERCEPTION}
    frame = {"id": "map"}
    sending = {"on": True}
    where = {"perception/button/pose": (0.42, -0.05, 0.76), "left/tcp_pose": (0.1, 0.3, 0.95),
             "right/tcp_pose": (0.25, -0.25, 0.9)}

    def publish():
        if not sending["on"]:
            return
        for topic, publisher in publishers.items():
            msg = PoseStamped()
            msg.header.stamp = probe.node.get_clock().now().to_msg()
            msg.header.frame_id = frame["id"]
            msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = where[topic]
            msg.pose.orientation.w = 1.0
            publisher.publish(msg)

    probe.node.create_timer(1 / 30, publish)
    # poses in a foreign frame are refused: two more diagnostics later it still holds for missing perception
    seen = len(diagnostics)
    diagnostics_of(probe, diagnostics, 20, lambda s: "no perception on" in s.message and len(diagnostics) > seen + 2,
                   "still holding with poses in frame 'map'")
    assert actions == []
    frame["id"] = "world"
    probe.spin_until(lambda: len(actions) >= 20, 40, "20 actions once perception is in the world frame")
    assert all(np.all(np.isfinite(a.values)) for a in actions)
    sending["on"] = False
    status, kv = diagnostics_of(probe, diagnostics, 20, lambda s: "stale" in s.message and "perception on" in s.message,
                                "a hold for stale perception")
    assert status.level == b"\x02" and int(kv["hold:perception on perception/button/pose stale"]) > 0


def test_a_recorded_rollout_becomes_a_video_and_a_plot(launch, probe, perception_checkpoint, tmp_path):
    from PIL import Image
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.bagio.reader import bag_info
    from fan_ros.ros import qos

    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    record = tmp_path / "rollout"
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    policy = launch("fan_ros.nodes.policy", "-p", f"checkpoint:={perception_checkpoint}", "-p", "use_sim_time:=true",
                    "-p", f"record_dir:={record}")
    bridge = launch("sim_bridge.node", "-p", "task:=press_button", "-p", "seed:=5", "-p", f"record_dir:={record}",
                    "-p", "cameras:=['cam_front']", "-p", "camera_width:=128", "-p", "camera_height:=96",
                    "-p", "camera_rate_hz:=10.0", "-p", "lockstep:=true")
    probe.spin_until(lambda: len(actions) >= 60, 60, "60 policy actions")
    # in lockstep every control period waits for the policy's command: one action per period, none between two
    # joint states (a tick without a new observation would run the action chunk ahead of the world)
    stamps = [a.header.stamp.sec * 10**9 + a.header.stamp.nanosec for a in actions]
    assert all(b > a for a, b in zip(stamps, stamps[1:])), np.diff(stamps)
    assert policy.stop() == 0 and bridge.stop() == 0
    images = bag_info(record / "sim_bridge_images.mcap").topics
    assert set(images) == {"/cam_front/color/image_raw", "/cam_front/color/camera_info"}  # only the camera asked for
    frames = images["/cam_front/color/image_raw"].count
    assert frames >= 15
    assert bag_info(record / "policy.mcap").topics["/perception/button/pose"].count > 0  # it records what it saw
    # what the nodes record opens with a standard reader and every message deserializes as it is (rclpy leaves
    # bytes after some messages, e.g. a JointState command without velocities; the recorder trims them)
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    read: dict[str, set[str]] = {}
    for bag in sorted(record.glob("*.mcap")):
        with AnyReader([bag], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
            for connection, _, raw in reader.messages():
                reader.deserialize(raw, connection.msgtype)
                read.setdefault(bag.name, set()).add(connection.topic)
    assert set(read) == {"policy.mcap", "sim_bridge.mcap", "sim_bridge_images.mcap"}
    assert {"/right/joint_ctrl_single", "/fan/action", "/fan/norm_stats"} <= read["policy.mcap"]
    assert "/right/joint_ctrl_single" in read["sim_bridge.mcap"]

    gif, png = tmp_path / "rollout.gif", tmp_path / "rollout.png"
    code, out, err = run_fan_ros("bag", "video", record / "sim_bridge_images.mcap", record / "sim_bridge.mcap",
                                 record / "policy.mcap", "--camera", "cam_front", "-o", gif)
    assert code == 0, err
    with Image.open(gif) as video:
        assert video.format == "GIF" and video.n_frames == frames
        assert video.width == 128 * 3 and video.height > 96 * 3  # scaled to >= 320 px, the text strip below
        video.seek(video.n_frames - 1)
        last = np.asarray(video.convert("RGB"))
    assert last[: 96 * 3].std() > 5  # a picture, not a blank frame
    assert last[96 * 3:].max() > 200  # the overlay's white text in the strip
    assert f"{frames} frames" in out

    code, out, err = run_fan_ros("bag", "plot", record / "policy.mcap", "-o", png)
    assert code == 0, err
    with Image.open(png) as plot:
        assert plot.format == "PNG" and plot.width > 1000 and plot.height > 500
    assert "normalized: " in out and "right measured: " in out and "right commanded: " in out

    code, _, err = run_fan_ros("bag", "video", record / "policy.mcap", "--camera", "cam_front", "-o", gif)
    assert code != 0 and "no topic ends in cam_front/color/image_raw" in err
    code, _, err = run_fan_ros("bag", "plot", ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap",
                               "-o", tmp_path / "calibration.png")
    assert code == 0, err  # a calibration bag: joints and commands, no normalized actions
