"""The publishers and subscriptions that several nodes share, each in one place: a node's diagnostics, per-arm
joint commands, HybridAction actions and per-arm joint states. What they publish goes through the node's
recorder, so it is in the node's bag."""

from __future__ import annotations

from typing import Any, Callable, Sequence

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from fan_ros_msgs.msg import HybridAction
from rclpy.duration import Duration
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..config import DEFAULT_DRIVER, driver_profiles
from ..core.drivers import DriverProfile, naming_problem
from ..core.embodiment import Embodiment
from ..core.errors import FanError
from ..core.interfaces import DIAGNOSTICS_TOPIC, joint_command_topic, joint_states_topic
from . import qos
from .conversions import diagnostic_status, hybrid_action_msg, joint_positions, joint_state
from .recorder import NotRecording

__all__ = ["ActionPublisher", "ArmCommands", "Diagnostics", "subscribe_joint_states"]


class Diagnostics:
    """`diagnostics` (diagnostic_msgs/DiagnosticArray): one array of statuses, stamped with the node's clock."""

    def __init__(self, node: Node, recorder: Any = None) -> None:
        self.node, self.recorder = node, recorder if recorder is not None else NotRecording()
        self.publisher = node.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, qos.DIAGNOSTICS)

    def publish(self, *statuses: DiagnosticStatus, stamp: Any = None, log_time_ns: int | None = None) -> None:
        """`stamp` (builtin_interfaces/Time) and the recording's `log_time_ns` default to the node's clock; a node
        that keeps its own time (the simulator's) passes both."""
        array = DiagnosticArray()
        array.header.stamp = stamp if stamp is not None else self.node.get_clock().now().to_msg()
        array.status = list(statuses)
        if self.recorder.problem:  # the node's own recording stopped (a full disk): said beside its statuses
            array.status.append(diagnostic_status(f"{self.node.get_name()}: recording", str(self.recorder.path),
                                                  DiagnosticStatus.ERROR, self.recorder.problem, {}))
        self.recorder.publish(self.publisher, DIAGNOSTICS_TOPIC, array, log_time_ns)


class ArmCommands:
    """Joint-position commands `<arm>/joint_ctrl_single` for each arm of the embodiment, carrying the PiPER
    driver's speed percent and gripper effort (ros.conversions.joint_state), the joints named as `driver` (a
    core.drivers.DriverProfile; the embodiment's own names without one) names them, in the embodiment's order.
    `managed`: lifecycle publishers (a lifecycle node's; they send only while it is active)."""

    def __init__(self, node: Node, embodiment: Embodiment, recorder: Any, *, speed_percent: float,
                 gripper_effort: float, driver: DriverProfile | None = None, managed: bool = False) -> None:
        self.node, self.embodiment, self.recorder = node, embodiment, recorder
        self.names = driver.names_for(embodiment.arm_joint_names) if driver else embodiment.arm_joint_names
        self.driver = {"speed_percent": float(speed_percent), "gripper_effort": float(gripper_effort)}
        create = node.create_lifecycle_publisher if managed else node.create_publisher
        self.publishers = {arm: create(JointState, joint_command_topic(arm), qos.COMMAND) for arm in embodiment.arms}

    def publish(self, targets: np.ndarray, arms: Sequence[str] | None = None, stamp: Any = None) -> None:
        """Command `arms` (all by default) to their slices of the whole-embodiment `targets`, stamped `stamp`
        (builtin_interfaces/Time; now by default)."""
        stamp = stamp if stamp is not None else self.node.get_clock().now().to_msg()
        for arm in self.embodiment.arms if arms is None else arms:
            msg = joint_state(self.names, targets[self.embodiment.arm_slice(arm)], stamp, **self.driver)
            self.recorder.publish(self.publishers[arm], joint_command_topic(arm), msg)

    def wait_for_all_acked(self, seconds: float) -> None:
        for publisher in self.publishers.values():
            publisher.wait_for_all_acked(Duration(seconds=seconds))


class ActionPublisher:
    """HybridAction on `topic`, the embodiment's dimension names, physical units or normalized (`managed`: a
    lifecycle publisher, as for ArmCommands)."""

    def __init__(self, node: Node, topic: str, names: Sequence[str], recorder: Any, *, managed: bool = False) -> None:
        self.node, self.topic, self.names, self.recorder = node, topic, tuple(names), recorder
        create = node.create_lifecycle_publisher if managed else node.create_publisher
        self.publisher = create(HybridAction, topic, qos.ACTION)

    def publish(self, values: np.ndarray, *, normalized: bool = False, fingerprint: str = "", stamp: Any = None) -> None:
        """`stamp` (builtin_interfaces/Time; now by default) lets two topics' messages of one tick share a stamp."""
        msg = hybrid_action_msg(values, self.names, normalized=normalized, fingerprint=fingerprint,
                                stamp=stamp if stamp is not None else self.node.get_clock().now().to_msg())
        self.recorder.publish(self.publisher, self.topic, msg)

    def wait_for_all_acked(self, seconds: float) -> None:
        self.publisher.wait_for_all_acked(Duration(seconds=seconds))


def subscribe_joint_states(node: Node, embodiment: Embodiment, on_position: Callable[[str, np.ndarray, JointState], None],
                           log_every_s: float = 1.0, qos_profile=qos.STATE, *,
                           on_invalid: Callable[[str, str], None] | None = None,
                           driver: str = DEFAULT_DRIVER) -> DriverProfile:
    """Subscribe `<arm>/joint_states_single` for each arm; `on_position(arm, positions, msg)` gets each valid one
    (the arm's joints by name, as the driver profile `driver`, config/drivers/<name>.yaml, names them). An invalid
    message (joints named as another driver's profile or none, a missing or twice-named joint, a length mismatch,
    a non-finite value) is logged, naming the topic and the cause, at most every `log_every_s`, handed to
    `on_invalid(arm, why)` and dropped. Returns the profile (for ArmCommands)."""
    profile, known = driver_profiles(driver, embodiment)
    names = profile.names_for(embodiment.arm_joint_names)

    def received(arm: str, msg: JointState) -> None:
        topic = joint_states_topic(arm)
        try:
            position = joint_positions(msg, names, topic)
        except FanError as exc:
            naming = naming_problem(msg.name, profile, known)
            why = f"{topic}: {naming}" if naming else str(exc)
            node.get_logger().error(f"{why}; dropped", throttle_duration_sec=log_every_s)
            if on_invalid is not None:
                on_invalid(arm, why)
            return
        on_position(arm, position, msg)

    for arm in embodiment.arms:
        node.create_subscription(JointState, joint_states_topic(arm), lambda msg, arm=arm: received(arm, msg), qos_profile)
    return profile
