"""Shared fixtures: the embodiment, the sample bags (made once per session) and the `fan_ros` CLI."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# torch in this process and in every process a test starts (they inherit it): one intra-op thread. The suite's
# policies are small, and with the other core busy (a second test worker, a node process) a second thread made
# training 10x slower (tools/make_demo_policy.py: 63 s with 2 threads, 6 s with 1, on the loaded 2-core machine)
os.environ.setdefault("OMP_NUM_THREADS", "1")


def pytest_collection_modifyitems(config, items):
    """The slow files first (a stable sort: the order within each file is kept), so that the two workers of
    `make test` start on the long files and share the short ones at the end, instead of one long file starting
    last."""
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)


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


def run_with_imports_blocked(blocked: set[str], code: str) -> subprocess.CompletedProcess:
    """Run `code` in a fresh interpreter where importing any of the top-level packages `blocked` raises
    ImportError("blocked: NAME"): proof that a package does without them."""
    blocker = (
        "import importlib.abc, sys\n"
        f"BLOCKED = {sorted(blocked)!r}\n"
        "class Block(importlib.abc.MetaPathFinder):\n"
        "    def find_spec(self, name, path=None, target=None):\n"
        "        if name.split('.')[0] in BLOCKED:\n"
        "            raise ImportError(f'blocked: {name}')\n"
        "        return None\n"
        "sys.meta_path.insert(0, Block())\n"
    )
    return subprocess.run([sys.executable, "-c", blocker + code], capture_output=True, text=True, timeout=60)


def interrupt_fan_ros(args, sig: int, ready=lambda: True, said: str | None = None,
                      timeout: float = 300) -> tuple[int, str, float]:
    """Start `fan_ros ARGS` in its own session, wait until `ready()` and (with `said`) until its output holds that
    text, send `sig` to its process group (what Ctrl-C does to a terminal's); (return code, stderr, seconds it
    took to stop). Signalled on what it did, never after a fixed wait; it must still be running then, and is
    killed if it does not stop within 30 s."""
    import os
    import tempfile
    import time

    import signal

    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        # as a terminal's foreground process has it: a shell starting pytest in the background (no job control)
        # leaves SIGINT ignored, and Python then installs no KeyboardInterrupt handler in the child
        proc = subprocess.Popen([sys.executable, "-m", "fan_ros.cli.main", *map(str, args)], cwd=ROOT,
                                stdout=out, stderr=err, text=True, start_new_session=True,
                                preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))

        def output() -> str:
            text = ""
            for f in (out, err):
                f.seek(0)
                text += f.read()
            return text

        try:
            deadline = time.monotonic() + timeout
            while time.monotonic() < deadline and proc.poll() is None and not (
                    ready() and (said is None or said in output())):
                time.sleep(0.1)
            assert proc.poll() is None, f"fan_ros {args[0]} ended before it was signalled: {output()[-3000:]}"
            assert said is None or said in output(), f"fan_ros {args[0]} never said {said!r}: {output()[-3000:]}"
            os.killpg(proc.pid, sig)
            sent = time.monotonic()
            proc.wait(timeout=30)
            stopped = time.monotonic() - sent
            err.seek(0)
            return proc.returncode, err.read(), stopped
        finally:
            if proc.poll() is None:
                os.killpg(proc.pid, 9)
                proc.wait()


@pytest.fixture(scope="module")
def world():
    """A simulated world (TINY renderer, 96x96 cameras) shared by a test module; tasks reset it as they need."""
    from sim_bridge.world import BimanualWorld

    w = BimanualWorld(seed=0, renderer="tiny")
    yield w
    w.close()


#: The deployable policy's cameras in the vision tests (sim bridge namespaces), and their frame size.
VISION_CAMERAS = ("cam_head", "cam_right_wrist")


@pytest.fixture(scope="session")
def checkpoint(tmp_path_factory) -> Path:
    """A tiny single-arm press_button policy (tools/make_demo_policy.py) under the sample q(C): one per test run,
    shared by every module that deploys it (a fixture imported into several modules is made once per module)."""
    out = tmp_path_factory.mktemp("policies") / "press_button"
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "make_demo_policy.py"), "-o", str(out), "--steps", "300",
                           "--single-arm"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return out


@pytest.fixture(scope="session")
def vision_demos(tmp_path_factory) -> Path:
    """Two press_button expert episodes with 32 px frames of VISION_CAMERAS (`fan_ros sim demos --cameras`)."""
    out = tmp_path_factory.mktemp("vision_demos")
    code, _, err = run_fan_ros("sim", "demos", "--task", "press_button", "-n", "2", "-o", out,
                               "--cameras", ",".join(VISION_CAMERAS), "--image-size", "32", timeout=300)
    assert code == 0, err
    return out / "press_button.mcap"


@pytest.fixture(scope="session")
def vision_checkpoint(vision_demos, tmp_path_factory) -> Path:
    """A tiny policy with an image encoder over VISION_CAMERAS (`fan_ros train --cameras`), under the sample q(C)."""
    out = tmp_path_factory.mktemp("vision_policy") / "press_button"
    code, stdout, err = run_fan_ros("train", vision_demos, "--stats", ROOT / "config" / "stats" / "sample_calibration.json",
                                    "-o", out, "--cameras", ",".join(VISION_CAMERAS), "--image-size", "32",
                                    "--steps", "40", "--hidden", "32", "--layers", "1", timeout=300)
    assert code == 0, err
    assert "cameras cam_head, cam_right_wrist at 32 px" in stdout
    return out


@pytest.fixture(scope="session")
def fan_ros_cli():
    """`fan_ros_cli("stats", "show", path)` -> (returncode, stdout, stderr)."""
    return run_fan_ros


# -- ROS integration harness: real executables as separate processes, each test in its own ROS domain -----
import fcntl
import itertools
import math
import random
import tempfile
import time

import numpy as np

from fan_ros.calibration.routine import rest_pose

_domains = itertools.count()
# Plain `pytest` (not `make test`) sets neither: a base drawn per run keeps two runs on one machine apart, and
# the localhost range is set here so that the test's own in-process nodes (the probe) keep to this machine as
# well as the node processes it starts (rclpy reads it when a context is created).
# (pytest-xdist's workers share the run's id: they draw the same base and split its sequence, see ros_domain)
_RUN_ID = os.environ.get("PYTEST_XDIST_TESTRUNUID")
_BASE_DOMAIN = int(os.environ.get("ROS_DOMAIN_ID") or (int(_RUN_ID, 16) % 100 if _RUN_ID else random.SystemRandom().randrange(100)))
os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _base_domain() -> int:
    return _BASE_DOMAIN


#: under pytest-xdist (`make test` runs two workers) each worker takes every n-th domain of the run's sequence
_WORKER = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0")[2:] or 0)
_WORKERS = int(os.environ.get("PYTEST_XDIST_WORKER_COUNT", "1"))

#: Domains 1..100 in ten blocks of ten. Each test process (a pytest-xdist worker, plain pytest, a mutation run)
#: holds one block for as long as it lives, by an exclusive flock on a file here (the kernel drops it when the
#: process ends, however it ends), and its tests take that block's domains in turn: test runs side by side on one
#: machine (make test beside a mutation run or another developer's run) then never share a domain, where a
#: sequence through all 100 made them meet now and then (seen: a calibrate node answering another run's probe).
_DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "fan_ros_test_domains"
_held_block: list = []  # [block, its open lock file], or [None] when all ten are held by other processes


def _domain_block() -> int | None:
    if not _held_block:
        _DOMAIN_LOCKS.mkdir(exist_ok=True)
        first = (_base_domain() - 1) % 100 // 10  # where this run starts looking (make test draws it at random)
        for k in range(10):
            block = (first + k + _WORKER) % 10
            lock = open(_DOMAIN_LOCKS / f"block_{block}.lock", "a")
            try:
                fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                lock.close()
                continue
            _held_block[:] = [block, lock]
            break
        else:
            _held_block[:] = [None]
    return _held_block[0]


@pytest.fixture
def ros_domain() -> int:
    """A ROS_DOMAIN_ID of this test alone (1..100): the next of the ten in this process's block (see
    _DOMAIN_LOCKS), so no test running at the same time on this machine has it, in this run or another."""
    block = _domain_block()
    if block is not None:
        return 10 * block + next(_domains) % 10 + 1
    # all ten blocks held by other test processes on this machine: the run's own sequence through all 100
    return (_base_domain() + 7 * (next(_domains) * _WORKERS + _WORKER)) % 100 + 1


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    from fan_ros.ros.processes import ros_env as env_for

    return env_for(domain, **extra)


@pytest.fixture
def launch(ros_domain, tmp_path):
    """launch(module, *ros_args) -> NodeProcess; every process is stopped (by process group) at teardown."""
    started: list[NodeProcess] = []

    from fan_ros.ros.processes import NodeProcess

    def start(module: str, *ros_args: str, name: str | None = None):
        name = name or module.rsplit(".", 1)[-1]
        process = NodeProcess(module, list(ros_args), ros_env(ros_domain), tmp_path / f"{name}.log", name)
        started.append(process)
        return process

    yield start
    for process in reversed(started):
        process.stop()


class RosProbe:
    """The test's own rclpy node (fan_ros.ros.processes.SideNode) in the test's domain, plus `collect`."""

    def __init__(self, domain: int) -> None:
        from fan_ros.ros.processes import SideNode

        self._side = SideNode(domain, "test_probe")
        self.node = self._side.node
        self.spin_until = self._side.spin_until
        self.spin_for = self._side.spin_for
        self.close = self._side.close

    def collect(self, msg_type, topic: str, qos) -> list:
        received: list = []
        self.node.create_subscription(msg_type, topic, received.append, qos)
        return received


@pytest.fixture
def probe(ros_domain):
    p = RosProbe(ros_domain)
    yield p
    p.close()


class Follower:
    """Test scaffolding for the robot (not a mock of the code under test), used where the simulator is not the
    subject: publishes `left|right/joint_states_single` at `rate_hz`, each arm moving towards its latest
    `left|right/joint_ctrl_single` command as a position-controlled arm would (first-order lag, time constant
    `tau_s`). `paused` stops publishing (a stale driver)."""

    def __init__(self, probe, embodiment, *, rate_hz: float = 100.0, tau_s: float = 0.04, start: np.ndarray | None = None,
                 publish: bool = True) -> None:
        from sensor_msgs.msg import JointState

        from fan_ros.ros import qos

        self.emb = embodiment
        self.names = list(embodiment.arm_joint_names)
        if start is None:
            start = np.concatenate([np.append(rest_pose(embodiment) + 0.05, 0.01) for _ in embodiment.arms])
        self.q = np.array(start, dtype=np.float64)
        self.target = self.q.copy()
        self.alpha = 1.0 - math.exp(-1.0 / (rate_hz * tau_s))
        self.paused = not publish
        self.commands: list[tuple[float, str, np.ndarray]] = []  # (monotonic time, arm, positions)
        self.driver_fields: list[tuple[str, list, list]] = []  # (arm, velocity, effort) of each command
        self.stamped: dict[str, list[tuple[float, np.ndarray]]] = {arm: [] for arm in embodiment.arms}  # (header stamp [s], positions)
        self.states: list[tuple[float, np.ndarray]] = []  # (monotonic time, 14-D state published)
        self._JointState = JointState
        self.node = probe.node
        self.pubs = {arm: probe.node.create_publisher(JointState, f"{arm}/joint_states_single", qos.STATE) for arm in embodiment.arms}
        for arm in embodiment.arms:
            probe.node.create_subscription(JointState, f"{arm}/joint_ctrl_single", lambda m, arm=arm: self._on_command(arm, m), qos.COMMAND)
        probe.node.create_timer(1.0 / rate_hz, self._tick)

    def _on_command(self, arm: str, msg) -> None:
        index = {n: i for i, n in enumerate(msg.name)}
        values = np.array([msg.position[index[n]] for n in self.names])
        self.commands.append((time.monotonic(), arm, values))
        self.driver_fields.append((arm, list(msg.velocity), list(msg.effort)))
        self.stamped[arm].append((msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9, values))
        self.target[self.emb.arm_slice(arm)] = values

    def _tick(self) -> None:
        self.q += self.alpha * (self.target - self.q)
        if self.paused:
            return
        stamp = self.node.get_clock().now().to_msg()
        for arm in self.emb.arms:
            msg = self._JointState()
            msg.header.stamp = stamp
            msg.name = self.names
            msg.position = [float(v) for v in self.q[self.emb.arm_slice(arm)]]
            self.pubs[arm].publish(msg)
        self.states.append((time.monotonic(), self.q.copy()))

    def commanded(self, arm: str) -> list[np.ndarray]:
        """The positions commanded to `arm` so far, in order."""
        return [q for _, a, q in self.commands if a == arm]


@pytest.fixture
def follower(probe, embodiment):
    # a pose away from the joint limits, tracking fast (half the way per 100 Hz tick: tau = 1 / (100 ln 2) s)
    start = np.array([0.0, 1.2, -1.2, 0.0, 0.3, 0.0, 0.02] * 2)
    return Follower(probe, embodiment, start=start, tau_s=1.0 / (100.0 * math.log(2.0)))


# -- `fan_ros serve` as a real process (openpi's websocket protocol), for the openpi backend tests -----------
import urllib.request

from fan_ros.ros.processes import ManagedProcess


class ServeProcess(ManagedProcess):
    """`fan_ros serve CHECKPOINT --host 127.0.0.1 --port PORT ...` in its own process group, log to a file. With
    port None it binds port 0 and the port is read from the line the server prints when it listens (no window
    between choosing a free port and binding it)."""

    def __init__(self, checkpoint, port: int | None, log: Path, *args: str) -> None:
        self.port = port
        super().__init__([sys.executable, "-m", "fan_ros.cli.main", "serve", str(checkpoint), "--host", "127.0.0.1",
                          "--port", str(port or 0), *args], None, log, "fan_ros serve")

    @property
    def url(self) -> str:
        return f"ws://127.0.0.1:{self.port}"

    def _listening_port(self) -> int | None:
        import re

        found = re.search(r" on ws://[^\s:]+:(\d+) ", self.log.read_text(errors="replace"))
        return int(found.group(1)) if found else None

    def healthy(self) -> bool:
        if self.port is None:
            self.port = self._listening_port()
            if self.port is None:
                return False
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{self.port}/healthz", timeout=1.0) as response:
                return response.status == 200
        except OSError:
            return False

    def wait_healthy(self, timeout: float = 60.0) -> "ServeProcess":
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                raise AssertionError(f"fan_ros serve exited early\n{self.output()}")
            if self.healthy():
                return self
            time.sleep(0.2)
        raise AssertionError(f"fan_ros serve not healthy after {timeout} s\n{self.output()}")


@pytest.fixture
def fan_serve(tmp_path):
    """fan_serve(checkpoint, *args, port=None) -> ServeProcess (healthy); all are stopped at teardown."""
    started: list[ServeProcess] = []

    def start(checkpoint, *args: str, port: int | None = None, wait: bool = True) -> ServeProcess:
        server = ServeProcess(checkpoint, port, tmp_path / f"serve_{len(started)}.log", *args)
        started.append(server)
        return server.wait_healthy() if wait else server

    yield start
    for server in reversed(started):
        server.stop()


def make_mlp_checkpoint(folder: Path, fingerprint: str, chunk: int = 4, seed: int = 0, single_arm: bool = True) -> Path:
    """A small deterministic (MLP) checkpoint with random weights under `fingerprint` (no training needed)."""
    import torch

    from fan_ros.policy.checkpoint import CheckpointMetadata, save_checkpoint
    from fan_ros.policy.models import build_model

    torch.manual_seed(seed)
    model = build_model({"kind": "mlp", "state_dim": 14, "action_dim": 14, "chunk": chunk, "hidden": 32, "layers": 2})
    save_checkpoint(folder, model.state_dict(), CheckpointMetadata(fingerprint, "FAN", model.config(), ("press_button",), single_arm))
    return folder


@pytest.fixture
def websocket_servers():
    """serve(handler) -> ws://127.0.0.1:PORT: a websockets server on a port of its own running `handler(websocket)`
    for each connection (a client dropping the connection ends the handler quietly); all shut down at teardown."""
    import threading

    from websockets.sync.server import serve as websockets_serve

    servers = []

    def serve(handler) -> str:
        def quietly(websocket):
            try:
                handler(websocket)
            except Exception:  # the client dropping the connection ends the handler
                pass

        server = websockets_serve(quietly, "127.0.0.1", 0)
        threading.Thread(target=server.serve_forever, daemon=True).start()
        servers.append(server)
        return f"ws://127.0.0.1:{server.socket.getsockname()[1]}"

    yield serve
    for server in servers:
        server.shutdown()

