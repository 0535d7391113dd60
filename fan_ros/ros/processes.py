"""Running nodes as separate processes, and a small rclpy node inside the caller's process.

Used by `make demo` and by the tests alike: every node gets its own process group (so stopping it stops all it
started), its own log file, and SIGINT first (a clean shutdown writes the recordings' footers), SIGKILL when
it does not exit in time.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

from ..config import dds_profile

__all__ = ["ros_env", "ros_params", "ManagedProcess", "NodeProcess", "SideNode"]

ROOT = Path(__file__).resolve().parents[2]


def ros_env(domain: int, **extra: str) -> dict[str, str]:
    """This process's environment for a node in ROS domain `domain`, discovery kept on this host, with the
    project's Fast DDS profile unless one is chosen already."""
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    profile = dds_profile()
    if profile is not None:
        env.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile))
    env.update(extra)
    return env


def ros_params(**params: Any) -> list[str]:
    """`-p name:=value` arguments (booleans as true/false)."""
    args: list[str] = []
    for name, value in params.items():
        args += ["-p", f"{name}:={json.dumps(value) if isinstance(value, bool) else value}"]
    return args


class ManagedProcess:
    """A command in its own process group (so stopping it stops its children), stdout and stderr to `log`."""

    def __init__(self, argv: list[str], env: dict[str, str] | None, log: Path, name: str) -> None:
        self.name = name
        self.log = log
        log.parent.mkdir(parents=True, exist_ok=True)
        self._log_file = open(log, "wb")
        self.proc = subprocess.Popen(argv, cwd=ROOT, env=env, stdout=self._log_file, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    @property
    def returncode(self) -> int | None:
        return self.proc.poll()

    def output(self) -> str:
        """The last 4000 characters of the log, headed by the name and exit status."""
        if not self._log_file.closed:
            self._log_file.flush()
        return f"--- {self.name} (exit {self.proc.returncode}) log:\n" + self.log.read_text(errors="replace")[-4000:]

    def wait(self, timeout: float) -> int:
        return self.proc.wait(timeout=timeout)

    def send_signal(self, sig: int = signal.SIGINT) -> None:
        """Send `sig` to the whole process group without waiting (several nodes then shut down side by side)."""
        if self.proc.poll() is None:
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                pass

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


class NodeProcess(ManagedProcess):
    """`python -m MODULE --ros-args ...` in its own process group, stdout and stderr to `log`."""

    def __init__(self, module: str, ros_args: list[str], env: dict[str, str], log: Path, name: str | None = None) -> None:
        super().__init__([sys.executable, "-m", module, "--ros-args", *ros_args], env, log,
                         name or module.rsplit(".", 1)[-1])


class SideNode:
    """An rclpy node in the calling process, in domain `domain`, with its own context and executor."""

    def __init__(self, domain: int, name: str) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self._rclpy = rclpy
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=domain)
        self.node = rclpy.create_node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def spin_for(self, seconds: float) -> None:
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.executor.spin_once(timeout_sec=0.05)

    def spin_until(self, predicate: Callable[[], Any], timeout: float, what: str = "condition") -> None:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return
            self.executor.spin_once(timeout_sec=0.05)
        if not predicate():
            raise TimeoutError(f"timed out after {timeout} s waiting for {what}")

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        self._rclpy.try_shutdown(context=self.context)
