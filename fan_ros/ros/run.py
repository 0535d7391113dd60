"""The Jazzy node life cycle, shared by every executable (fan_ros's nodes and the sim bridge): init, spin, and a
clean shutdown on Ctrl-C/SIGTERM with every recording closed."""

from __future__ import annotations

import os
import signal
import sys
from typing import Callable, Sequence

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node

from ..config import dds_profile
from ..core.errors import FanError
from ..core.parameters import help_requested, node_help
from .errors import StartupError
from .lifecycle import ManagedNode

__all__ = ["run_node", "node_help", "StartupError", "use_default_dds_profile", "shut_down_cleanly"]


def use_default_dds_profile() -> None:
    """Point Fast DDS at config/fastdds_profile.xml (16 MiB shared memory for camera frames) unless the user
    chose a profile; must run before rclpy.init creates the participant."""
    profile = dds_profile()
    if profile is not None:
        os.environ.setdefault("FASTRTPS_DEFAULT_PROFILES_FILE", str(profile))


def shut_down_cleanly(*steps: Callable[[], object]) -> None:
    """Run the shutdown `steps` (close recordings, destroy the node, shut rclpy down) to the end. The signal
    that stopped the node may still be on its way to Python as a KeyboardInterrupt (rclpy's handler shuts the
    context down first and then calls Python's), and a second Ctrl-C may follow: either, arriving in the middle,
    would leave a recording without its footer and the process dying of SIGINT. So further SIGINT/SIGTERM are
    ignored from here (SIGKILL still ends it), and a step an interrupt cut short is run again."""
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    for step in steps:
        for _ in range(3):
            try:
                step()
                break
            except KeyboardInterrupt:
                continue


class _StopRequest:
    """Set by SIGINT/SIGTERM; the spin loop below polls it. The handler must not call into rclpy: Python runs it
    in the main thread between two bytecodes, which may be inside `Context.ok()` (the executor asks it on every
    turn) while that holds the context's lock, a non-reentrant threading.Lock that `try_shutdown` takes again:
    the node then hung for good on Ctrl-C (seen under load as a policy node killed -9 after 10 s of SIGINT)."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum, frame) -> None:
        self.signal = signum


#: How often the spin loop looks at the stop request when nothing else wakes it (a node's timers usually do).
STOP_POLL_S = 0.1


def run_node(make: Callable[[], Node], args: Sequence[str] | None = None, *, help_text: Callable[[], str] | None = None) -> int:
    """Create the node with `make`, spin until shutdown; a startup error is logged and exits with status 1.

    Ctrl-C or SIGTERM (a test, launch) ends the spin after the callback in progress, with the context still
    valid, so the node's `close()` (if it has one) can publish (the sim bridge's final score) and every
    recording gets its footer; then the node is destroyed and rclpy shut down. A node that finishes a job by
    itself (e.g. teleop's scripted run) sets `exit_code` and shuts the context down (`rclpy.try_shutdown()`);
    that code is the process's exit status. A lifecycle node (fan_ros.ros.lifecycle.ManagedNode) is started
    with `start()`: configured and activated (a refusal is a startup error), or left unconfigured for a
    lifecycle manager when its parameter `lifecycle` is true; its `close()` is the shutdown transition. With -h/--help before any --ros-args, `help_text()` is printed and
    nothing starts (fan_ros.core.parameters.node_help).
    """
    if help_text is not None and help_requested(args if args is not None else sys.argv):
        print(help_text())
        return 0
    use_default_dds_profile()
    rclpy.init(args=args)
    # replaces rclpy's own handlers (installed by init), which shut the context down and then chain to Python's
    # default one: under load that ended a node by SIGINT itself now and then (exit -2, no footer)
    stop = _StopRequest()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, stop)
    node = None
    code = 0
    executor = rclpy.get_global_executor()
    try:
        try:
            node = make()
            if isinstance(node, ManagedNode):
                node.start()  # configure + activate now, or wait unconfigured for a lifecycle manager
            executor.add_node(node)
            while stop.signal is None and rclpy.ok():
                executor.spin_once(timeout_sec=STOP_POLL_S)
        except (StartupError, FanError, ValueError) as exc:
            print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
            code = 1
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception:  # noqa: BLE001 - rclpy raises RCLError, InvalidHandle, ... from a spin it was shut under
            if rclpy.ok():  # a real error; after a node's own shutdown it only ends the spin
                raise
    except KeyboardInterrupt:  # a KeyboardInterrupt raised while the first one was being handled
        pass
    finally:
        steps: list[Callable[[], object]] = []
        if node is not None:
            code = code or int(getattr(node, "exit_code", 0) or 0)
            close = getattr(node, "close", None)
            if close is not None:
                steps.append(close)
            steps.append(lambda: executor.remove_node(node))
            steps.append(node.destroy_node)
        steps.append(rclpy.try_shutdown)
        shut_down_cleanly(*steps)
    return code
