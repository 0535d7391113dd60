"""The launch files (for ROS installs; the launch packages are not on PyPI) name real executables and real
parameters: checked statically against setup.py's console_scripts and the nodes' declarations."""

import ast
import re

import pytest

from conftest import ROOT

ENTRY = re.compile(r"'([a-z_]+) = ([a-z_.]+):main'")
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))


def nodes_in(path):
    tree = ast.parse(path.read_text())
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kwargs = {k.arg: k.value for k in call.keywords}
            params = []
            for item in getattr(kwargs.get("parameters"), "elts", []):
                params += [k.value for k in item.keys]
            yield ast.literal_eval(kwargs["package"]), ast.literal_eval(kwargs["executable"]), params


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_files_use_real_executables_and_parameters(path):
    scripts = dict(ENTRY.findall((ROOT / "setup.py").read_text()))
    found = list(nodes_in(path))
    assert found, f"{path.name} starts no nodes"
    for package, executable, params in found:
        assert package == "fan_ros"
        assert executable in scripts, f"{path.name}: no console script {executable!r}"
        module = ROOT / (scripts[executable].replace(".", "/") + ".py")
        source = module.read_text()
        for name in params:
            if name == "use_sim_time":
                continue  # every node has it
            assert f'"{name}"' in source, f"{path.name}: {executable} declares no parameter {name!r}"


def test_launch_files_are_installed():
    setup = (ROOT / "setup.py").read_text()
    assert "glob('launch/*.py')" in setup and LAUNCH_FILES


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_files_keep_a_users_dds_profile(path):
    """FASTRTPS_DEFAULT_PROFILES_FILE is set only as a default: its value is the variable itself, falling back to
    our profile (launch's EnvironmentVariable substitution with default_value)."""
    tree = ast.parse(path.read_text())
    sets = [c for c in ast.walk(tree) if isinstance(c, ast.Call) and getattr(c.func, "id", None) == "SetEnvironmentVariable"]
    profile_sets = [c for c in sets if ast.literal_eval(c.args[0]) == "FASTRTPS_DEFAULT_PROFILES_FILE"]
    assert profile_sets, f"{path.name} does not set the DDS profile"
    for call in profile_sets:
        value = call.args[1]
        assert isinstance(value, ast.Call) and getattr(value.func, "id", None) == "EnvironmentVariable", ast.dump(value)
        assert ast.literal_eval(value.args[0]) == "FASTRTPS_DEFAULT_PROFILES_FILE"
        assert "default_value" in {k.arg for k in value.keywords}
    assert re.search(r"from launch\.substitutions import [^\n]*\bEnvironmentVariable\b", path.read_text())
