"""policy as a real process against a real stats_server and a joint-state follower: what crosses the wire,
and the faults it must survive (no server, other statistics, NaN output, stale joints, beyond-limit output)."""

import shutil

import numpy as np

from conftest import ROOT

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"


def edited_checkpoint(source, dest, edit):
    """A copy of a real checkpoint with its last layer's bias changed by `edit` (a faulty model)."""
    from safetensors import safe_open
    from safetensors.torch import load_file, save_file

    shutil.copytree(source, dest)
    with safe_open(str(dest / "model.safetensors"), framework="pt") as f:
        header = f.metadata()  # the fingerprint the weights were saved under stays
    tensors = load_file(str(dest / "model.safetensors"))
    last = sorted(k for k in tensors if k.endswith(".bias"))[-1]
    edit(tensors[last])
    save_file(tensors, str(dest / "model.safetensors"), metadata=header)
    return dest


def diagnostics_of(probe, received, timeout=20, predicate=lambda s: True, what="policy diagnostics"):
    def find():
        for array in reversed(received):
            for status in array.status:
                if status.name == "policy" and predicate(status):
                    return status
        return None

    probe.spin_until(lambda: find() is not None, timeout, what)
    status = find()
    return status, {kv.key: kv.value for kv in status.values}


def more_diagnostics(probe, received, n, timeout=20):
    """Wait for n more policy diagnostics (one a second): time for something to happen, counted in messages."""
    def count():
        return sum(1 for array in received for status in array.status if status.name == "policy")

    start = count()
    probe.spin_until(lambda: count() >= start + n, timeout, f"{n} more policy diagnostics")


def subscribe_all(probe):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.ros import qos

    return probe.collect(HybridAction, "fan/action", qos.ACTION), probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)


def test_acts_under_the_served_statistics_within_limits(launch, probe, follower, checkpoint, tmp_path):
    from fan_ros.config import load_embodiment
    from fan_ros.core.stats_file import NormStats

    fingerprint = NormStats.load(SAMPLE).fingerprint
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    policy = launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", f"record_dir:={tmp_path / 'rec'}")
    probe.spin_until(lambda: len(actions) >= 30 and min(len(follower.commanded(arm)) for arm in ("left", "right")) >= 30, 30,
                     "30 actions on fan/action and 30 commands per arm")
    assert all(a.stats_fingerprint == fingerprint and not a.normalized for a in actions)
    e = load_embodiment()
    for arm in ("left", "right"):
        commands = np.array(follower.commanded(arm))
        assert len(commands) >= 30
        lower, upper = e.lower_limits[e.arm_slice(arm)], e.upper_limits[e.arm_slice(arm)]
        assert np.all(commands >= lower - 1e-12) and np.all(commands <= upper + 1e-12)
    values = np.array([a.values for a in actions])
    assert np.all(np.abs(values[:, :6]) == 0.0)  # single-arm checkpoint: the left arm is held
    assert np.all(np.abs(values[:, 7:13]) <= e.max_joint_delta_per_step + 1e-12)
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: s.level == b"\x00")
    assert kv["acting"] == "True" and float(kv["tick_ms_p99"]) > 0
    assert policy.stop() == 0, policy.output()
    from fan_ros.bagio.reader import bag_info

    info = bag_info(tmp_path / "rec" / "policy.mcap")
    for topic in ("/fan/action", "/fan/action_normalized", "/right/joint_ctrl_single", "/right/joint_states_single", "/fan/norm_stats"):
        assert info.topics[topic].count > 0, topic
    assert info.kind == "deployment"


def test_without_a_stats_server_it_holds(launch, probe, follower, checkpoint):
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}")
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: s.level == b"\x02")
    assert "stats server not available" in status.message
    more_diagnostics(probe, diagnostics, 1)
    assert actions == []
    held = np.array(follower.commanded("right")[-5:])
    assert len(held) == 5 and np.allclose(held, held[0], atol=1e-6)  # re-commands where it is


def test_a_hostile_statistics_message_is_refused_and_the_node_lives(launch, probe, follower, checkpoint):
    """A latched fan/norm_stats whose provenance nests 200,000 levels (it killed the node with RecursionError, and
    a restarted node again) is refused with a reason while the node holds; the real statistics then arrive."""
    from builtin_interfaces.msg import Time
    from fan_ros_msgs.msg import NormStats as NormStatsMsg

    from fan_ros.core.stats_file import NormStats
    from fan_ros.ros import qos
    from fan_ros.ros.conversions import norm_stats_msg

    hostile = norm_stats_msg(NormStats.load(SAMPLE), Time())
    hostile.provenance_json = "[" * 200_000 + "]" * 200_000
    publisher = probe.node.create_publisher(NormStatsMsg, "fan/norm_stats", qos.LATCHED)
    publisher.publish(hostile)
    actions, diagnostics = subscribe_all(probe)
    policy = launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}")
    status, _ = diagnostics_of(probe, diagnostics, predicate=lambda s: "nested too deeply" in s.message,
                               what="a refusal of the hostile statistics")
    assert status.level == b"\x02" and "refusing to act" in status.message and actions == []
    assert policy.proc.poll() is None, policy.output()
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")  # the service answers with the real file
    probe.spin_until(lambda: len(actions) >= 10, 30, "acting once real statistics come")
    assert policy.proc.poll() is None


def test_other_statistics_are_refused(launch, probe, follower, checkpoint, tmp_path):
    from fan_ros.core.stats_file import NormStats

    other = NormStats.load(SAMPLE)
    other = NormStats(other.action.expanded(2.5), other.state, "FAN-exp", {"derived_from": other.fingerprint})
    path = other.save(tmp_path / "other.json")
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={path}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}")
    status, _ = diagnostics_of(probe, diagnostics, predicate=lambda s: "refusing" in s.message, what="a refusal")
    assert other.fingerprint in status.message and status.level == b"\x02"
    more_diagnostics(probe, diagnostics, 1)
    assert actions == []


def test_nan_output_holds_with_an_error(launch, probe, follower, checkpoint, tmp_path):
    broken = edited_checkpoint(checkpoint, tmp_path / "nan", lambda bias: bias.fill_(float("nan")))
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={broken}")
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: "not finite" in s.message, what="a NaN hold")
    assert status.level == b"\x02" and int(kv["nonfinite_outputs"]) > 0
    assert actions == []
    commands = np.array(follower.commanded("right"))
    assert len(commands) > 0 and np.all(np.isfinite(commands))


def test_stale_joint_states_hold(launch, probe, follower, checkpoint):
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "stale_after_s:=0.2")
    probe.spin_until(lambda: len(actions) >= 10, 30, "the policy acting")
    follower.paused = True
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: "stale" in s.message, what="a stale hold")
    count = len(actions)
    more_diagnostics(probe, diagnostics, 2)
    assert len(actions) == count  # no new actions while stale
    follower.paused = False
    probe.spin_until(lambda: len(actions) > count + 5, 10, "acting again after the joints come back")


def test_beyond_limit_outputs_are_clamped_and_counted(launch, probe, follower, checkpoint, tmp_path):
    from fan_ros.config import load_embodiment

    wild = edited_checkpoint(checkpoint, tmp_path / "wild", lambda bias: bias.fill_(40.0))
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={wild}")
    probe.spin_until(lambda: len(actions) >= 60, 30, "actions")
    e = load_embodiment()
    commands = np.array(follower.commanded("right"))
    assert np.all(commands <= e.upper_limits[7:] + 1e-12) and np.all(commands >= e.lower_limits[7:] - 1e-12)
    assert np.isclose(commands[-1], e.upper_limits[7:]).sum() >= 6  # driven into the upper limits and stopped there
    values = np.array([a.values for a in actions])
    assert np.all(np.abs(values[:, 7:13]) <= e.max_joint_delta_per_step + 1e-12)
    # a diagnostics message from a tick where the node acts: under a loaded machine a joint-state message can
    # arrive late and the node rightly holds for that tick (ERROR, "holding: ..."), which is not what this checks
    status, kv = diagnostics_of(probe, diagnostics, predicate=lambda s: int(dict((v.key, v.value) for v in s.values).get("clamped:right_joint1", 0)) > 0
                                and not s.message.startswith("holding"))
    assert float(kv["saturation:right_joint1"]) > 0.9, kv
    assert status.level == b"\x01" and "outside [-1, 1]" in status.message, status.message


def test_stale_camera_holds(launch, probe, follower, checkpoint):
    from sensor_msgs.msg import Image

    from fan_ros.ros import qos

    publisher = probe.node.create_publisher(Image, "cam_test/color/image_raw", qos.IMAGE)
    camera = {"on": True}

    def frame():
        if camera["on"]:
            msg = Image(width=4, height=2, encoding="rgb8", step=12)
            msg.data = bytes(24)
            publisher.publish(msg)

    probe.node.create_timer(0.05, frame)
    actions, diagnostics = subscribe_all(probe)
    launch("fan_ros.nodes.stats_server", "-p", f"stats_file:={SAMPLE}")
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "cameras:=['cam_test']", "-p", "stale_after_s:=0.2")
    probe.spin_until(lambda: len(actions) >= 10, 30, "the policy acting with a fresh camera")
    camera["on"] = False
    status, _ = diagnostics_of(probe, diagnostics, predicate=lambda s: "cam_test images stale" in s.message, what="a camera hold")
    assert status.level == b"\x02"
    count = len(actions)
    more_diagnostics(probe, diagnostics, 2)
    assert len(actions) == count
    held = np.array(follower.commanded("right")[-3:])
    assert np.allclose(held, held[0], atol=1e-6)
    camera["on"] = True
    probe.spin_until(lambda: len(actions) > count + 5, 10, "acting again once the camera is back")


def test_live_parameters_apply_or_refuse_and_the_rest_are_read_only(launch, probe, follower, checkpoint):
    """`ros2 param set` on the running node: replan_every and stale_after_s are accepted and read back, an
    out-of-range value and a read-only parameter are refused with the reason."""
    from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
    from rcl_interfaces.srv import GetParameters, SetParameters

    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "stats_source:=file",
           "-p", f"stats_file:={SAMPLE}")
    setter = probe.node.create_client(SetParameters, "policy/set_parameters")
    getter = probe.node.create_client(GetParameters, "policy/get_parameters")
    probe.spin_until(lambda: setter.service_is_ready() and getter.service_is_ready(), 20, "policy's parameter services")

    def set_one(name, value):
        kind = {int: ParameterType.PARAMETER_INTEGER, float: ParameterType.PARAMETER_DOUBLE,
                str: ParameterType.PARAMETER_STRING}[type(value)]
        field = {int: "integer_value", float: "double_value", str: "string_value"}[type(value)]
        future = setter.call_async(SetParameters.Request(parameters=[
            Parameter(name=name, value=ParameterValue(type=kind, **{field: value}))]))
        probe.spin_until(future.done, 10, f"setting {name}")
        return future.result().results[0]

    assert set_one("replan_every", 3).successful
    assert set_one("stale_after_s", 0.5).successful
    out_of_range = set_one("stale_after_s", -1.0)
    assert not out_of_range.successful and "stale_after_s" in out_of_range.reason
    read_only = set_one("checkpoint", "/elsewhere")
    assert not read_only.successful and "read-only" in read_only.reason
    future = getter.call_async(GetParameters.Request(names=["replan_every", "stale_after_s", "checkpoint"]))
    probe.spin_until(future.done, 10, "reading the parameters back")
    replan, stale, ckpt = future.result().values
    assert replan.integer_value == 3 and stale.double_value == 0.5 and ckpt.string_value == str(checkpoint)


def test_commands_carry_the_drivers_speed_and_gripper_force_when_asked(launch, probe, follower, checkpoint):
    """The PiPER driver reads a command's last velocity as its speed percent and its last effort as the gripper
    force; the policy fills them from speed_percent / gripper_effort (every command, hold or act)."""
    launch("fan_ros.nodes.policy", "-p", f"checkpoint:={checkpoint}", "-p", "stats_source:=file",
           "-p", f"stats_file:={SAMPLE}", "-p", "speed_percent:=25.0", "-p", "gripper_effort:=1.5")
    probe.spin_until(lambda: len(follower.driver_fields) >= 20, 30, "20 joint commands")
    assert {arm for arm, _, _ in follower.driver_fields} == {"left", "right"}
    for _, velocity, effort in follower.driver_fields:
        assert velocity == [0.0] * 6 + [25.0] and effort == [0.0] * 6 + [1.5]
