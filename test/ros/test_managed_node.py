"""fan_ros.ros.lifecycle.ManagedNode in this process: what configure creates, cleanup destroys; a refused configure
leaves nothing behind and the node unconfigured; activate's endpoints live only while active; lifecycle false
starts the node active, and a refusal then raises for run_node to report."""

from __future__ import annotations

import pytest

from fan_ros.core.errors import FanError
from fan_ros.core.parameters import LIFECYCLE, Parameter


@pytest.fixture
def context():
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=99)
    yield ctx
    rclpy.try_shutdown(context=ctx)


def make(context, *, refuse: str = "", lifecycle: bool = True):
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from fan_ros.ros.lifecycle import ManagedNode

    class Node(ManagedNode):
        def __init__(self):
            super().__init__("managed_test", (Parameter("what", "x", "a parameter for the test"), LIFECYCLE),
                             context=context)
            self.closed = []
            self.managed = lifecycle  # (what -p lifecycle:=... sets)

        def configure(self):
            self.resources.callback(lambda: self.closed.append("configured resource"))
            self.publisher = self.create_publisher(String, "out", 1)
            self.create_timer(10.0, lambda: None)
            if refuse:
                raise FanError(refuse)

        def activate(self):
            self.create_service(Trigger, "served", lambda request, response: response)

    return Node()


def names(node):
    return ({p.topic_name for p in node.publishers}, {s.srv_name.lstrip("/") for s in node.services}, len(list(node.timers)))


def test_cleanup_destroys_what_configure_made_and_deactivate_what_activate_made(context):
    from fan_ros.ros.lifecycle import TransitionCallbackReturn as R

    node = make(context)
    before = names(node)
    assert node.state_label == "unconfigured" and node.params == {"what": "x"}
    assert node.trigger_configure() == R.SUCCESS and node.state_label == "inactive" and node.configured
    publishers, services, timers = names(node)
    assert "/out" in publishers and timers == before[2] + 1
    assert node.trigger_activate() == R.SUCCESS and node.active
    assert "served" in names(node)[1]
    assert node.trigger_deactivate() == R.SUCCESS and not node.active
    assert "served" not in names(node)[1] and "/out" in names(node)[0]
    assert node.trigger_cleanup() == R.SUCCESS and node.state_label == "unconfigured"
    assert names(node) == before and node.closed == ["configured resource"]
    assert node.trigger_configure() == R.SUCCESS and node.attempt == 2  # again, from nothing
    node.close()  # the process ends: shut down from wherever it is, releasing everything
    assert node.state_label == "finalized" and names(node) == before
    node.destroy_node()


def test_a_refused_configure_leaves_nothing_and_the_node_unconfigured(context):
    from fan_ros.ros.lifecycle import TransitionCallbackReturn as R

    node = make(context, refuse="/x/stats.json: the file was edited after freezing")
    before = names(node)
    assert node.trigger_configure() == R.FAILURE
    assert node.state_label == "unconfigured" and not node.configured
    assert names(node) == before and node.closed == ["configured resource"]
    assert "edited after freezing" in str(node.failure)
    node.destroy_node()


def test_started_without_a_manager_it_is_active_or_raises_the_refusal(context):
    node = make(context, lifecycle=False)
    node.start()
    assert node.state_label == "active"
    node.destroy_node()
    refused = make(context, refuse="/x/stats.json: no such statistics file", lifecycle=False)
    with pytest.raises(FanError, match="no such statistics file"):
        refused.start()
    assert refused.state_label == "unconfigured"
    refused.destroy_node()
