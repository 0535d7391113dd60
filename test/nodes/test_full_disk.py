"""issue 27: a full disk ended calibrate mid-trajectory ("File too large", no file named), left `bag recover`
with an unreadable output and `stats export` with a `.partial` file. The disk is filled for real here: each
process runs under `prlimit --fsize` (RLIMIT_FSIZE: a write past the limit fails with EFBIG, as the issue's
machine did), no stand-in for the file system."""

from __future__ import annotations

import shutil
import subprocess
import sys

import pytest

from conftest import ROOT, ros_env

pytestmark = pytest.mark.skipif(shutil.which("prlimit") is None, reason="needs util-linux prlimit")

SAMPLE = ROOT / "config" / "stats" / "sample_calibration.json"
CAL_BAG = ROOT / "bags" / "calibration" / "sample" / "trajectory_00.mcap"


def limited(fsize: int, *argv: str) -> list[str]:
    return ["prlimit", f"--fsize={fsize}", sys.executable, *argv]


def fan_ros_limited(fsize: int, *args: object) -> subprocess.CompletedProcess:
    return subprocess.run(limited(fsize, "-m", "fan_ros.cli.main", *map(str, args)), cwd=ROOT, capture_output=True,
                          text=True, timeout=300)


def test_bag_recover_on_a_full_disk_names_the_output_and_leaves_nothing(tmp_path):
    out = tmp_path / "recovered.mcap"
    done = fan_ros_limited(20_000, "bag", "recover", CAL_BAG, "-o", out)  # the bag is ~400 kB
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1, done.stderr
    assert lines[0] == f"fan_ros bag: error: {out}: cannot write it (File too large); nothing was kept"
    assert not out.exists()


def test_stats_export_on_a_full_disk_names_the_file_and_leaves_no_partial_file(tmp_path):
    folder = tmp_path / "assets"
    done = fan_ros_limited(1_000, "stats", "export", SAMPLE, "--format", "openpi", "-o", folder)
    lines = done.stderr.strip().splitlines()
    assert done.returncode == 2 and len(lines) == 1 and "File too large" in lines[0] and str(folder) in lines[0], done.stderr
    assert not list(folder.glob("*.partial")), list(folder.iterdir())


def test_a_policy_node_whose_recording_fills_the_disk_says_so_and_goes_on_acting(ros_domain, probe, follower, checkpoint,
                                                                                tmp_path):
    from diagnostic_msgs.msg import DiagnosticArray
    from fan_ros_msgs.msg import HybridAction

    from fan_ros.bagio.reader import recover
    from fan_ros.ros import qos
    from fan_ros.ros.processes import ManagedProcess, NodeProcess

    actions = probe.collect(HybridAction, "fan/action", qos.ACTION)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    env = ros_env(ros_domain)
    server = NodeProcess("fan_ros.nodes.stats_server", ["-p", f"stats_file:={SAMPLE}"], env, tmp_path / "server.log")
    record = tmp_path / "rec"
    policy = ManagedProcess(limited(150_000, "-m", "fan_ros.nodes.policy", "--ros-args", "-p", f"checkpoint:={checkpoint}",
                                    "-p", f"record_dir:={record}"), env, tmp_path / "policy.log", "policy")
    try:
        def recording_status():
            for array in reversed(diagnostics):
                for status in array.status:
                    if status.name == "policy: recording":
                        return status
            return None

        probe.spin_until(lambda: recording_status() is not None, 120, "the policy's recording to fill the disk")
        status = recording_status()
        assert status.level == b"\x02" and status.hardware_id == str(record / "policy.mcap")
        assert status.message == f"recording to {record / 'policy.mcap'} stopped: File too large"
        count = len(actions)
        probe.spin_until(lambda: len(actions) >= count + 30, 30, "acting on after the recording stopped")
        assert policy.proc.poll() is None, policy.output()
        assert policy.stop() == 0, policy.output()
        log = policy.log.read_text()
        assert "Traceback" not in log and log.count("stopped: File too large") == 1, log[-3000:]
    finally:
        policy.stop()
        server.stop()
    report = recover(record / "policy.mcap", tmp_path / "back.mcap")  # what was flushed before the disk filled
    assert report.messages > 100 and report.topics.get("/fan/action", 0) > 10, report


def test_calibrate_on_a_full_disk_aborts_the_trajectory_by_name_and_lives(ros_domain, probe, embodiment, tmp_path):
    """The issue's case: calibrate ended with exit 2 mid-trajectory, naming no file."""
    from diagnostic_msgs.msg import DiagnosticArray
    from std_srvs.srv import Trigger
    from test_calibrate import ActionSource, call

    from conftest import Follower
    from fan_ros.ros import qos
    from fan_ros.ros.processes import ManagedProcess

    Follower(probe, embodiment)
    source = ActionSource(probe, embodiment)
    diagnostics = probe.collect(DiagnosticArray, "diagnostics", qos.DIAGNOSTICS)
    bags = tmp_path / "bags"
    calibrate = ManagedProcess(limited(120_000, "-m", "fan_ros.nodes.calibrate", "--ros-args", "-p", f"bag_root:={bags}",
                                       "-p", "session:=full", "-p", f"stats_dir:={tmp_path / 'stats'}"),
                               ros_env(ros_domain), tmp_path / "calibrate.log", "calibrate")
    try:
        start = probe.node.create_client(Trigger, "calibrate/start_trajectory")
        probe.spin_until(start.service_is_ready, 30, "calibrate's services")
        source.running = True
        assert call(probe, start, Trigger.Request()).success
        bag = bags / "full" / "trajectory_00.mcap"

        def aborted():
            for array in reversed(diagnostics):
                for status in array.status:
                    if status.name == "calibrate: recording" and "aborted" in status.message:
                        return status
            return None

        probe.spin_until(lambda: aborted() is not None, 120, "the trajectory aborted by the full disk")
        status = aborted()
        assert status.message == f"idle; the last aborted trajectory: recording to {bag} stopped: File too large"
        assert {kv.key: kv.value for kv in status.values}["aborted_path"] == str(bag)
        # the operator goes on: (RLIMIT_FSIZE bounds each file, so a new one has room, as a freed disk would)
        again = call(probe, start, Trigger.Request())
        assert again.success and again.message.endswith("trajectory_01.mcap"), again.message
        assert calibrate.proc.poll() is None, calibrate.output()
        assert calibrate.stop() == 0, calibrate.output()
        log = calibrate.log.read_text()
        assert "trajectory 0 aborted after" in log and f"fan_ros bag recover {bag}" in log and "Traceback" not in log
    finally:
        calibrate.stop()
