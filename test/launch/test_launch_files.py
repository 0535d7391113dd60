"""The launch files (for ROS installs; the launch packages are not on PyPI) name real executables and real
parameters: checked statically against setup.py's console_scripts and the nodes' declarations."""

import ast
import re

import pytest

from conftest import ROOT

ENTRY = re.compile(r"'([a-z_]+) = ([a-z_.]+):main'")
#: a node's parameter table lives beside the code it configures (fan_ros.<package>.parameters)
TABLE_IMPORT = re.compile(r"^from \.\.([a-z_]+)\.parameters import", re.M)
#: a node whose parameters are declared in a module beside it (sim_bridge/bridge_parameters.py)
SIBLING_IMPORT = re.compile(r"^from \.([a-z_]*parameters) import", re.M)
#: other packages' nodes the launch files start, with the parameters their published interfaces declare
#: (Piper_ros's piper_single_ctrl node; realsense-ros 4.x's camera node)
FOREIGN = {
    ("piper", "piper_single_ctrl"): {"can_port"},  # the rest are spelled by the driver profile: PIPER_PARAMETERS
    ("realsense2_camera", "realsense2_camera_node"): {"serial_no", "camera_name", "rgb_camera.color_profile",
                                                       "enable_color", "enable_depth"},
}
#: each Piper_ros version's declared parameters (config/drivers/*.yaml name the commit each was read at)
PIPER_PARAMETERS = {
    "piper_ros_main": {"can_port", "auto_enable", "gripper_exist", "gripper_val_mutiple"},
    "piper_ros_no_aloha": {"can_port", "auto_enable", "girpper_exist", "rviz_ctrl_flag"},
}
LAUNCH_FILES = sorted((ROOT / "launch").glob("*.launch.py"))


def nodes_in(path):
    tree = ast.parse(path.read_text())
    for call in ast.walk(tree):
        if isinstance(call, ast.Call) and getattr(call.func, "id", None) == "Node":
            kwargs = {k.arg: k.value for k in call.keywords}
            params = []
            for item in getattr(kwargs.get("parameters"), "elts", []):
                params += [k.value for k in item.keys if isinstance(k, ast.Constant)]  # (computed keys: a profile's)
            yield ast.literal_eval(kwargs["package"]), ast.literal_eval(kwargs["executable"]), params


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_launch_files_use_real_executables_and_parameters(path):
    scripts = dict(ENTRY.findall((ROOT / "setup.py").read_text()))
    found = list(nodes_in(path))
    assert found, f"{path.name} starts no nodes"
    for package, executable, params in found:
        if package != "fan_ros":
            known = FOREIGN.get((package, executable))
            assert known is not None, f"{path.name}: {package}/{executable} is not a node we know the interface of"
            assert set(params) <= known, f"{path.name}: {executable} has no parameter(s) {set(params) - known}"
            continue
        assert executable in scripts, f"{path.name}: no console script {executable!r}"
        module = ROOT / (scripts[executable].replace(".", "/") + ".py")
        source = module.read_text()
        for package_name in TABLE_IMPORT.findall(source):
            source += (ROOT / "fan_ros" / package_name / "parameters.py").read_text()
        for sibling in SIBLING_IMPORT.findall(source):
            source += (module.parent / f"{sibling}.py").read_text()
        for name in params:
            if name == "use_sim_time":
                continue  # every node has it
            declared = (name == "driver" and "driver_parameter()" in source) or f'declare(self, "{name}"' in source or f'declare(node, "{name}"' in source or f'Parameter("{name}"' in source or f'number("{name}"' in source
            assert declared, f"{path.name}: {executable} declares no parameter {name!r}"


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


def test_the_real_robot_launch_puts_each_arm_in_its_namespace_and_names_cameras_as_the_sim_does():
    """Each arm's driver under PushRosNamespace('left'/'right') and no remapping (it then listens on
    <arm>/joint_ctrl_single), cameras named after the sim bridge's namespaces, speed_percent passed to the policy."""
    path = ROOT / "launch" / "real_robot.launch.py"
    source = path.read_text()
    assert "remappings" not in source
    assert 'arm_driver("left", profile)' in source and 'arm_driver("right", profile)' in source
    assert "PushRosNamespace(arm)" in source
    assert "from fan_ros.ros.launch_arguments import REAL_CAMERAS as CAMERAS" in source
    assert "*[camera(c) for c in CAMERAS]" in source
    from fan_ros.ros.launch_arguments import REAL_CAMERAS
    from sim_bridge.world import CAMERAS as SIM_CAMERAS, camera_namespace

    assert set(REAL_CAMERAS) == {camera_namespace(c) for c in SIM_CAMERAS}
    policy = [params for package, executable, params in nodes_in(path) if executable == "policy"]
    assert policy and "speed_percent" in policy[0]


def _string_args(call: ast.Call) -> set[str]:
    return {a.value for a in call.args if isinstance(a, ast.Constant) and isinstance(a.value, str)}


@pytest.mark.parametrize("path", LAUNCH_FILES, ids=lambda p: p.name)
def test_every_launch_configuration_a_launch_file_reads_is_declared_there(path):
    """Each argument comes from fan_ros.ros.launch_arguments (one definition, one description) and every
    LaunchConfiguration a file reads is one it declares."""
    from fan_ros.ros.launch_arguments import ARGUMENTS

    calls = [c for c in ast.walk(ast.parse(path.read_text())) if isinstance(c, ast.Call) and isinstance(c.func, ast.Name)]
    declared = set().union(*[_string_args(c) for c in calls if c.func.id == "launch_arguments"])
    read = set().union(*[_string_args(c) for c in calls if c.func.id == "LaunchConfiguration"])
    assert declared and declared <= set(ARGUMENTS)
    assert read <= declared, f"{path.name} reads undeclared argument(s) {read - declared}"
    assert not [c for c in calls if c.func.id == "DeclareLaunchArgument" and c.args], "declared outside the table"


def test_launch_arguments_take_the_table_and_a_file_s_own_defaults():
    from fan_ros.core.errors import ConfigurationError
    from fan_ros.ros.launch_arguments import ARGUMENTS, REAL_CAMERAS, launch_arguments

    assert launch_arguments("sim", "stats_file") == [
        {"name": "sim", "description": "start the PyBullet stand-in robot", "default_value": "false"},
        {"name": "stats_file", "description": "frozen statistics file to serve", "default_value": ""}]
    required = launch_arguments("sim", "stats_file", sim="true", stats_file=None)
    assert required[0]["default_value"] == "true" and "default_value" not in required[1]  # no default: required
    assert {f"serial_{c.removeprefix('cam_')}" for c in REAL_CAMERAS} <= set(ARGUMENTS)
    with pytest.raises(ConfigurationError, match=r"\['nope'\] are not defined"):
        launch_arguments("sim", nope="1")
    used = set().union(*[_string_args(c) for p in LAUNCH_FILES for c in ast.walk(ast.parse(p.read_text()))
                         if isinstance(c, ast.Call) and getattr(c.func, "id", "") == "launch_arguments"])
    serials = {a for a in ARGUMENTS if a.startswith("serial_")}  # declared by a comprehension over REAL_CAMERAS
    assert set(ARGUMENTS) - serials == used, "an argument no launch file declares"


def test_the_real_robot_launch_refuses_missing_empty_or_repeated_camera_serials():
    """realsense-ros attaches a node without serial_no to the first camera it finds: the four serials are
    required arguments (no default) and checked at launch time (an OpaqueFunction before any node starts)."""
    from fan_ros.core.errors import ConfigurationError
    from fan_ros.ros.launch_arguments import camera_serial_arguments, check_camera_serials

    source = (ROOT / "launch" / "real_robot.launch.py").read_text()
    assert "**{name: None for name in camera_serial_arguments()}" in source
    assert source.index("OpaqueFunction(function=refuse_bad_serials)") < source.index("OpaqueFunction(function=arm_drivers)")
    names = camera_serial_arguments()
    assert names == ["serial_front", "serial_head", "serial_left_wrist", "serial_right_wrist"]
    good = {n: f"_12345678901{i}" for i, n in enumerate(names)}
    check_camera_serials(good)  # four distinct serials pass
    with pytest.raises(ConfigurationError, match=r"\['serial_head'\]: no serial number"):
        check_camera_serials({**good, "serial_head": "  "})
    with pytest.raises(ConfigurationError, match=r"\['serial_front', 'serial_head', 'serial_left_wrist', 'serial_right_wrist'\]: no serial"):
        check_camera_serials({})
    with pytest.raises(ConfigurationError, match=r"\['serial_front', 'serial_right_wrist'\] give the same serial number"):
        check_camera_serials({**good, "serial_right_wrist": good["serial_front"].lstrip("_")})  # with or without '_'


def test_the_venv_installs_launch_files_where_ros2_launch_finds_them():
    """`ros2 launch fan_ros X.launch.py` finds X by os.walk over the package's share folder (ros2launch's
    get_share_file_path_from_package), which does not follow a linked folder: the bootstrap links each file."""
    import os

    from ament_index_python.packages import get_package_share_directory

    share = get_package_share_directory("fan_ros")
    found = {f for _, _, files in os.walk(share) for f in files if f.endswith(".launch.py")}
    assert found == {p.name for p in LAUNCH_FILES}
    assert not os.path.islink(os.path.join(share, "launch")) and not os.path.islink(os.path.join(share, "config"))
    walked = {os.path.relpath(os.path.join(d, f), os.path.join(share, "config")) for d, _, files in
              os.walk(os.path.join(share, "config")) for f in files}
    assert walked == {str(p.relative_to(ROOT / "config")) for p in (ROOT / "config").rglob("*") if p.is_file()
                      and "__pycache__" not in p.parts}


def test_the_arm_drivers_take_their_parameter_spellings_from_the_driver_profile():
    """Piper_ros main declares gripper_exist and gripper_val_mutiple, the no-aloha branch girpper_exist and no
    scale: the launch file spells each from the profile `driver:=` names, never a fixed key the other lacks."""
    from fan_ros.config import driver_names, load_driver

    source = (ROOT / "launch" / "real_robot.launch.py").read_text()
    assert "gripper = {profile.gripper_parameter: True}" in source
    assert 'profile.enable["auto_enable_parameter"]: LaunchConfiguration("auto_enable")' in source
    assert "OpaqueFunction(function=arm_drivers)" in source and '"driver": LaunchConfiguration("driver")' in source
    assert driver_names() == sorted(PIPER_PARAMETERS)
    for name, declared in PIPER_PARAMETERS.items():
        profile = load_driver(name)
        used = {"can_port", profile.enable["auto_enable_parameter"], profile.gripper_parameter,
                *([profile.gripper_scale_parameter] if profile.gripper_scale_parameter else [])}
        assert used <= declared, (name, used - declared)
