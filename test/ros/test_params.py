"""fan_ros.ros.params on a real rclpy node: declared ranges refuse, read-only parameters refuse, and a live
parameter's change reaches its setter (or the setter's refusal reaches the caller); a live parameter without a
setter is a startup error."""

from __future__ import annotations

import pytest
from rclpy.parameter import Parameter as RosParameter

from fan_ros.core.errors import ConfigurationError
from fan_ros.core.parameters import Parameter
from fan_ros.ros.errors import ParameterError
from fan_ros.ros.params import apply_live_changes, declare_table

TABLE = [
    Parameter("rate_hz", 10.0, "how often", at_least=1.0, at_most=100.0, live=True),
    Parameter("label", "x", "what it is called", live=True),
    Parameter("path", "/tmp/a", "where it is"),
]


def test_live_changes_reach_their_setters_and_refusals_reach_the_caller(probe):
    values = declare_table(probe.node, TABLE)
    assert values == {"rate_hz": 10.0, "label": "x", "path": "/tmp/a"}
    applied = []

    def set_label(value):
        if not value:
            raise ConfigurationError("must not be empty")
        applied.append(("label", value))

    apply_live_changes(probe.node, TABLE, {"rate_hz": lambda v: applied.append(("rate_hz", v)), "label": set_label})
    [ok] = probe.node.set_parameters([RosParameter("rate_hz", value=20.0)])
    assert ok.successful and applied == [("rate_hz", 20.0)]
    [refused] = probe.node.set_parameters([RosParameter("label", value="")])
    assert not refused.successful and refused.reason == "parameter 'label': must not be empty"
    assert probe.node.get_parameter("label").value == "x"  # a refused value is not taken
    [out_of_range] = probe.node.set_parameters([RosParameter("rate_hz", value=500.0)])
    assert not out_of_range.successful and applied == [("rate_hz", 20.0)]
    [read_only] = probe.node.set_parameters([RosParameter("path", value="/tmp/b")])
    assert not read_only.successful and "read-only" in read_only.reason


def test_a_live_parameter_without_a_setter_is_refused_at_startup(probe):
    declare_table(probe.node, TABLE)
    with pytest.raises(ParameterError, match=r"live parameters \['label', 'rate_hz'\] need exactly one setter each"):
        apply_live_changes(probe.node, TABLE, {"rate_hz": print})


def test_a_refused_parameter_undoes_the_ones_set_with_it(probe):
    """`ros2 param set` of several parameters at once (set_parameters_atomically): the second refused leaves the
    first as it was, in the node's value and in what its setter last applied."""
    declare_table(probe.node, TABLE)
    current = {}

    def set_label(value):
        if not value:
            raise ConfigurationError("must not be empty")
        current["label"] = value

    apply_live_changes(probe.node, TABLE, {"rate_hz": lambda v: current.__setitem__("rate_hz", v), "label": set_label})
    result = probe.node.set_parameters_atomically([RosParameter("rate_hz", value=30.0), RosParameter("label", value="")])
    assert not result.successful and result.reason == "parameter 'label': must not be empty"
    assert probe.node.get_parameter("rate_hz").value == 10.0 and current == {"rate_hz": 10.0}
    ok = probe.node.set_parameters_atomically([RosParameter("rate_hz", value=30.0), RosParameter("label", value="y")])
    assert ok.successful and current == {"rate_hz": 30.0, "label": "y"}
