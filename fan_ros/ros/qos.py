"""Named QoS profiles, one per kind of stream, so publishers and subscribers always match."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

__all__ = ["STATE", "RECORDED_STATE", "COMMAND", "ACTION", "IMAGE", "CLOCK", "LATCHED", "DIAGNOSTICS", "EVENTS"]

#: Joint states from the driver or the bridge (200 Hz), for a node that acts on the latest ones (the policy).
STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: The same for a node whose recording is the product (calibrate) and for the bridge's publishers: 2 s at 200 Hz,
#: so a recorder that falls behind for a moment (a busy machine, a lockstep burst) loses no state. With depth 10 a
#: lockstep calibration on a loaded machine lost one state in 23,000, enough to move a state q99 by 0.3% of its width.
RECORDED_STATE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=400, reliability=ReliabilityPolicy.RELIABLE)
#: Joint commands to the driver: reliable, a short queue (a late command is worse than none).
COMMAND = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: HybridAction streams (teleop/action, fan/action): what calibration records, so a reader that falls behind
#: (a loaded machine, a replay at 8x) must not lose any: 100 deep (over 3 s at 30 Hz) on both ends.
ACTION = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
#: Camera frames: best effort, newest only (a stale frame is useless; no retransmission of megabytes).
IMAGE = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=2, reliability=ReliabilityPolicy.BEST_EFFORT)
#: /clock, as rclpy's TimeSource subscribes to it.
CLOCK = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.BEST_EFFORT)
#: Frozen statistics: latched, so a late subscriber still gets them.
LATCHED = QoSProfile(
    history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
#: diagnostics.
DIAGNOSTICS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=10, reliability=ReliabilityPolicy.RELIABLE)
#: Sparse events that must not be lost (calibrate/checklist): reliable, a deep queue.
EVENTS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE)
