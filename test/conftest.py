"""Shared fixtures: the embodiment, the sample bags (made once per session) and the `fan_ros` CLI."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def embodiment():
    from fan_ros.config import load_embodiment

    return load_embodiment()


@pytest.fixture(scope="session")
def sample_bags(tmp_path_factory) -> Path:
    """A fresh copy of the sample bags (tools/make_sample_bags.py), never the repo's bags/."""
    out = tmp_path_factory.mktemp("sample_bags")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools" / "make_sample_bags.py"), "-o", str(out)],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    return out


def run_fan_ros(*args: object, timeout: float = 120, cwd: Path | None = None) -> tuple[int, str, str]:
    """Run `fan_ros ARGS...` as a subprocess; (returncode, stdout, stderr)."""
    proc = subprocess.run(
        [sys.executable, "-m", "fan_ros.cli.main", *map(str, args)],
        cwd=cwd or ROOT, capture_output=True, text=True, timeout=timeout,
    )
    return proc.returncode, proc.stdout, proc.stderr


@pytest.fixture(scope="session")
def fan_ros_cli():
    """`fan_ros_cli("stats", "show", path)` -> (returncode, stdout, stderr)."""
    return run_fan_ros


# -- ROS integration harness: real executables as separate processes, each test in its own ROS domain -----
import itertools
import os
import signal
import time

_domains = itertools.count()


def _base_domain() -> int:
    return int(os.environ.get("ROS_DOMAIN_ID", "0") or 0)


@pytest.fixture
def ros_domain() -> int:
    """A ROS_DOMAIN_ID of this test alone (1..100), derived from the run's own so parallel runs differ too."""
    return (_base_domain() + 7 * next(_domains)) % 100 + 1


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    env = dict(os.environ)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    profile = ROOT / "config" / "fastdds_profile.xml"
    if profile.is_file():
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile))
    env.update(extra)
    return env


class NodeProcess:
    """One executable started as `python -m MODULE --ros-args ...` in its own process group."""

    def __init__(self, module: str, ros_args: list[str], domain: int, log_dir: Path, name: str | None = None) -> None:
        self.name = name or module.rsplit(".", 1)[-1]
        self.log = log_dir / f"{self.name}.log"
        self._log_file = open(self.log, "wb")
        self.proc = subprocess.Popen(
            [sys.executable, "-m", module, "--ros-args", *ros_args], cwd=ROOT, env=ros_env(domain),
            stdout=self._log_file, stderr=subprocess.STDOUT, start_new_session=True,
        )

    def output(self) -> str:
        if not self._log_file.closed:
            self._log_file.flush()
        return f"--- {self.name} (exit {self.proc.returncode}) log:\n" + self.log.read_text(errors="replace")[-4000:]

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def stop(self, sig: int = signal.SIGINT, timeout: float = 10.0) -> int | None:
        """Signal the whole process group, then SIGKILL it if it has not exited in `timeout`."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
                self.proc.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(timeout=5)
            except ProcessLookupError:
                pass
        try:  # children of the node, if any, go too
            os.killpg(self.proc.pid, signal.SIGKILL)
        except (ProcessLookupError, PermissionError):
            pass
        self._log_file.close()
        return self.proc.returncode


@pytest.fixture
def launch(ros_domain, tmp_path):
    """launch(module, *ros_args) -> NodeProcess; every process is stopped (by process group) at teardown."""
    started: list[NodeProcess] = []

    def start(module: str, *ros_args: str, name: str | None = None) -> NodeProcess:
        process = NodeProcess(module, list(ros_args), ros_domain, tmp_path, name)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()


class RosProbe:
    """An rclpy node inside the test process, in the test's domain, with helpers to wait for things."""

    def __init__(self, domain: int) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node("test_probe", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_until(self, predicate, timeout: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        if not predicate():
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def collect(self, msg_type, topic: str, qos) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self.rclpy.try_shutdown(context=self.context)


@pytest.fixture
def probe(ros_domain):
    p = RosProbe(ros_domain)
    yield p
    p.close()


class FollowerRobot:
    """Test scaffolding for a robot (used where the simulator is not the subject): publishes
    `left|right/joint_states_single` at `rate_hz` and moves each joint a share of the way to the last command
    on `left|right/joint_ctrl_single`. `paused = True` stops its joint states (a stale driver)."""

    HOME = [0.0, 1.2, -1.2, 0.0, 0.3, 0.0, 0.02]
    NAMES = ["joint1", "joint2", "joint3", "joint4", "joint5", "joint6", "gripper"]

    def __init__(self, probe: RosProbe, rate_hz: float = 100.0, gain: float = 0.5) -> None:
        from sensor_msgs.msg import JointState

        from fan_ros.ros import qos

        self.JointState = JointState
        self.node = probe.node
        self.position = {arm: list(self.HOME) for arm in ("left", "right")}
        self.target = {arm: list(self.HOME) for arm in ("left", "right")}
        self.commands = {arm: [] for arm in ("left", "right")}
        self.paused = False
        self.gain = gain
        self.pubs = {arm: self.node.create_publisher(JointState, f"{arm}/joint_states_single", qos.STATE) for arm in self.position}
        for arm in self.position:
            self.node.create_subscription(JointState, f"{arm}/joint_ctrl_single", lambda m, a=arm: self._command(a, m), qos.COMMAND)
        self.timer = self.node.create_timer(1.0 / rate_hz, self._publish)

    def _command(self, arm, msg) -> None:
        index = {n: i for i, n in enumerate(msg.name)}
        target = [msg.position[index[n]] for n in self.NAMES]
        self.commands[arm].append(target)
        self.target[arm] = target

    def _publish(self) -> None:
        if self.paused:
            return
        stamp = self.node.get_clock().now().to_msg()
        for arm, pub in self.pubs.items():
            self.position[arm] = [p + self.gain * (t - p) for p, t in zip(self.position[arm], self.target[arm])]
            msg = self.JointState()
            msg.header.stamp = stamp
            msg.name = list(self.NAMES)
            msg.position = [float(v) for v in self.position[arm]]
            pub.publish(msg)


@pytest.fixture
def follower(probe):
    return FollowerRobot(probe)
