"""The Jazzy node life cycle, shared by every executable: init, spin, and a clean shutdown on Ctrl-C/SIGTERM."""

from __future__ import annotations

import os
import signal
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..config import config_dir
from ..core.errors import FanError

__all__ = ["run_node", "StartupError", "use_default_dds_profile"]


class StartupError(RuntimeError):
    """The node cannot come up (bad parameter, missing or tampered file); the message says why."""


def use_default_dds_profile() -> None:
    """Point Fast DDS at config/fastdds_profile.xml (16 MiB shared memory for camera frames) unless the user
    chose a profile; must run before rclpy.init creates the participant."""
    if "FASTRTPS_DEFAULT_PROFILES_FILE" in os.environ:
        return
    try:
        profile = config_dir() / "fastdds_profile.xml"
    except FileNotFoundError:
        return
    if profile.is_file():
        os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] = str(profile)


def run_node(make: Callable[[], Node], args: Sequence[str] | None = None) -> int:
    """Create the node with `make`, spin until shutdown; a startup error is logged and exits with status 1.

    A node that finishes a job by itself (e.g. teleop's scripted run) sets `exit_code` and shuts the context
    down (`rclpy.try_shutdown()`); that code is the process's exit status.
    """
    use_default_dds_profile()
    rclpy.init(args=args)
    # SIGTERM (e.g. from a test or launch) shuts down like Ctrl-C, so recordings get their footer.
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    node = None
    code = 0
    try:
        node = make()
        rclpy.spin(node)
    except (StartupError, FanError, ValueError) as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = 1
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            code = code or int(getattr(node, "exit_code", 0) or 0)
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
