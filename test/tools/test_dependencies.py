"""Every library the package imports is declared: Python distributions in setup.py (and pinned in
requirements/python.txt), ROS packages as exec_depend in package.xml, with rosdep keys where rosdep has them."""

from __future__ import annotations

import ast
import re
import sys
import xml.etree.ElementTree as ET

from conftest import ROOT

#: Import name -> distribution name, where they differ.
DISTRIBUTION = {"yaml": "pyyaml", "openpi_client": "openpi-client", "mcap_ros2": "mcap-ros2-support", "PIL": "pillow"}
#: Python libraries rosdep has a key for (package.xml names them).
ROSDEP_KEYS = {"numpy": "python3-numpy", "yaml": "python3-yaml", "matplotlib": "python3-matplotlib",
               "tqdm": "python3-tqdm", "PIL": "python3-pil"}
#: What the ROS install (package.xml) provides, not pip.
ROS_PACKAGES = {"rclpy", "builtin_interfaces", "rcl_interfaces", "std_msgs", "sensor_msgs", "diagnostic_msgs",
                "rosgraph_msgs", "std_srvs", "launch", "launch_ros", "fan_ros_msgs", "geometry_msgs", "lifecycle_msgs"}
OWN = {"fan_ros", "sim_bridge"}


def imports_under(*folders: str) -> set[str]:
    found = set()
    for folder in folders:
        for path in (ROOT / folder).rglob("*.py"):
            for node in ast.walk(ast.parse(path.read_text())):
                if isinstance(node, ast.Import):
                    found |= {a.name.split(".")[0] for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    found.add(node.module.split(".")[0])
    return {m for m in found if m not in sys.stdlib_module_names and m not in OWN}


def _setup_names() -> set[str]:
    text = (ROOT / "setup.py").read_text()
    block = text[text.index("install_requires="):text.index("zip_safe")]
    return set(re.findall(r"'([A-Za-z0-9_.-]+)'", block)) - {"policy", "sim", "serve", "test"}


def test_every_import_of_the_package_is_declared():
    used = imports_under("fan_ros", "sim_bridge", "launch")
    declared = _setup_names()
    exec_depends = {e.text for e in ET.parse(ROOT / "package.xml").getroot().iter("exec_depend")}
    pinned = {re.split(r"[=<>]", line)[0].strip().lower() for line in (ROOT / "requirements" / "python.txt").read_text().splitlines()
              if line.strip() and not line.startswith("#")}
    for module in sorted(used):
        if module in ROS_PACKAGES:
            assert module in exec_depends, f"package.xml: no exec_depend for {module}"
            continue
        distribution = DISTRIBUTION.get(module, module)
        assert distribution in declared, f"setup.py does not declare {distribution} (imported as {module})"
        assert distribution.lower() in pinned, f"requirements/python.txt does not pin {distribution}"
        if module in ROSDEP_KEYS:
            assert ROSDEP_KEYS[module] in exec_depends, f"package.xml: no rosdep key {ROSDEP_KEYS[module]}"


def test_nothing_is_declared_that_nothing_imports():
    used = imports_under("fan_ros", "sim_bridge", "launch") | imports_under("test", "bench", "tools")
    names = {DISTRIBUTION.get(m, m) for m in used}
    # the openpi client's undeclared needs and the test runner's plugins are installed, not imported
    unused = _setup_names() - names - {"pytest-timeout", "hypothesis", "pytest"}
    assert not unused, f"setup.py declares what nothing imports: {sorted(unused)}"
