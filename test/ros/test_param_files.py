"""config/params/<node>.yaml: each node's parameters at their defaults as a ROS 2 parameters file, written by
tools/make_param_files.py from the nodes' own tables. The committed files are what the tool writes now (so no file
states another default than its node declares), rclpy reads each back to those defaults, and a real node takes
its parameters from an edited copy."""

from __future__ import annotations

import importlib.util

from rclpy.parameter import Parameter as RosParameter
from rclpy.parameter import parameter_dict_from_yaml_file

from conftest import ROOT


def tool():
    spec = importlib.util.spec_from_file_location("make_param_files", ROOT / "tools" / "make_param_files.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_committed_files_are_what_the_tables_say():
    for node, text in tool().files().items():
        path = ROOT / "config" / "params" / f"{node}.yaml"
        assert path.read_text() == text, f"{path} is stale: run python tools/make_param_files.py"
    assert sorted(p.stem for p in (ROOT / "config" / "params").glob("*.yaml")) == sorted(tool().files())


def test_rclpy_reads_each_file_back_to_the_defaults():
    from fan_ros.policy.parameters import POLICY_PARAMETERS
    from sim_bridge.bridge_parameters import BRIDGE_PARAMETERS

    for node, table in (("policy", POLICY_PARAMETERS), ("sim_bridge", BRIDGE_PARAMETERS)):
        loaded = parameter_dict_from_yaml_file(str(ROOT / "config" / "params" / f"{node}.yaml"))
        assert list(loaded) == [p.name for p in table]
        for p in table:
            assert RosParameter.from_parameter_msg(loaded[p.name]).value == p.default, (node, p.name)


def test_a_node_takes_its_parameters_from_an_edited_copy(launch, tmp_path):
    import time

    from fan_ros.core.stats_file import NormStats

    sample = ROOT / "config" / "stats" / "sample_calibration.json"
    text = (ROOT / "config" / "params" / "stats_server.yaml").read_text()
    edited = tmp_path / "stats_server.yaml"
    edited.write_text(text.replace('stats_file: ""', f'stats_file: "{sample}"'))
    server = launch("fan_ros.nodes.stats_server", "--params-file", str(edited))
    said = f"serving {NormStats.load(sample).fingerprint}"
    deadline = time.monotonic() + 60
    while said not in server.output() and server.returncode is None and time.monotonic() < deadline:
        time.sleep(0.1)
    assert said in server.output() and server.returncode is None, server.output()
