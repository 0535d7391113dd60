"""fan_ros.ros.run.run_node in a real process: Ctrl-C and SIGTERM end the node cleanly (close() runs with the
context still valid, exit status 0), even when the signal lands while the main thread holds rclpy's context
lock, which the executor takes on every turn (`Context.ok()`): a handler that called into rclpy there hung."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap

import pytest

NODE = textwrap.dedent("""
    import os, signal, sys
    import rclpy
    from rclpy.node import Node
    from fan_ros.ros.run import run_node

    class SignalledUnderTheLock(Node):
        def __init__(self):
            super().__init__("signalled_under_the_context_lock")
            self.ticks = 0
            self.create_timer(0.02, self.tick)

        def tick(self):
            self.ticks += 1
            if self.ticks == 3:
                with self.context._lock:  # what Context.ok() holds (a non-reentrant threading.Lock)
                    os.kill(os.getpid(), signal.{sig})
                    for _ in range(100_000):  # Python runs the signal's handler here, the lock still held
                        pass

        def close(self):
            print(f"closed after {{self.ticks}} ticks, context ok: {{rclpy.ok()}}", flush=True)

    sys.exit(run_node(SignalledUnderTheLock, []))
""")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_signal_under_the_context_lock_ends_the_node_cleanly(sig):
    proc = subprocess.Popen([sys.executable, "-c", NODE.format(sig=sig)], stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, start_new_session=True)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        out, _ = proc.communicate()
        pytest.fail(f"the node hung after {sig} under the context lock:\n{out}")
    assert proc.returncode == 0, out
    assert "context ok: True" in out, out  # close() may still publish
    assert "closed after 3 ticks" in out, out  # it stopped after the callback in progress, not later
