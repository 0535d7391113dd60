#!/usr/bin/env bash
# Build the development venv from nothing (called by `make venv` and every make target that needs it):
#   1. python3 -m venv .venv, upgrade pip
#   2. pip install requirements/ros-jazzy.txt + requirements/python.txt in one resolver run
#   3. fix up the ROS wheels' *__rosidl_generator_pyExport.cmake files (their build machine's python and
#      numpy include paths) so that rosidl can build Python bindings against this venv
#   4. cmake configure/build/install msg_specs/ (fan_ros_msgs) into the venv prefix (build dir build/msg_specs)
#   5. pip install -e . (the fan_ros console script), plus ros2-run style links in .venv/lib/fan_ros/
#   6. smoke-check the result with no ROS environment variables set, then write .venv/.bootstrap-stamp
# A second run whose inputs (requirement files, msg_specs/, setup.py, setup.cfg, package.xml, this script,
# the base python) are unchanged finds the stamp and exits at once. Delete .venv to start from nothing.
#
# Environment knobs: PYTHON (base interpreter, default python3), FAN_ROS_VENV (default <repo>/.venv),
# FAN_ROS_FORCE_BOOTSTRAP=1 (ignore the stamp).
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
VENV=${FAN_ROS_VENV:-$ROOT/.venv}
BASE_PY=${PYTHON:-python3}
BUILD_DIR=$ROOT/build/msg_specs
STAMP=$VENV/.bootstrap-stamp
VPY=$VENV/bin/python

log() { printf 'bootstrap_venv: %s\n' "$*" >&2; }
die() { printf 'bootstrap_venv: ERROR: %s\n' "$*" >&2; exit 1; }
trap 'rc=$?; printf "bootstrap_venv: FAILED (exit %s) at line %s: %s\n" "$rc" "$LINENO" "$BASH_COMMAND" >&2' ERR

cd "$ROOT"

command -v "$BASE_PY" >/dev/null 2>&1 || die "no '$BASE_PY' on PATH (set PYTHON=/path/to/python3.11)"
command -v cmake >/dev/null 2>&1 || die "cmake not found (apt-get install cmake)"
command -v c++ >/dev/null 2>&1 || die "no C/C++ compiler found (apt-get install build-essential)"

# lib/fan_ros/<executable>, the ament index marker and share/fan_ros/ (see step 5); run on every call, also when
# the venv is up to date, so a launch or config file added since the bootstrap is linked too (well under 1 s)
link_into_venv() {
"$VPY" - "$VENV" "$ROOT" <<'PY' || die "linking into $VENV failed"
import os, shutil, sys
from importlib.metadata import distribution

venv, root = sys.argv[1], sys.argv[2]


def link(target: str, link_path: str) -> None:
    os.makedirs(os.path.dirname(link_path), exist_ok=True)
    if os.path.islink(link_path) or os.path.isfile(link_path):
        os.unlink(link_path)
    elif os.path.isdir(link_path):
        shutil.rmtree(link_path)
    os.symlink(os.path.relpath(target, os.path.dirname(link_path)), link_path)


libexec = os.path.join(venv, 'lib', 'fan_ros')
shutil.rmtree(libexec, ignore_errors=True)
for ep in distribution('fan_ros').entry_points:
    if ep.group == 'console_scripts':
        script = os.path.join(venv, 'bin', ep.name)
        if not os.path.exists(script):
            sys.exit(f'bootstrap_venv: ERROR: console script {script} was not installed')
        link(script, os.path.join(libexec, ep.name))
share = os.path.join(venv, 'share')
link(os.path.join(root, 'resource', 'fan_ros'),
     os.path.join(share, 'ament_index', 'resource_index', 'packages', 'fan_ros'))
# a link per file, in real folders, as colcon --symlink-install makes them: `ros2 launch fan_ros X.launch.py`
# finds X by os.walk over share/fan_ros, which does not descend into a linked folder
link(os.path.join(root, 'package.xml'), os.path.join(share, 'fan_ros', 'package.xml'))
for name in ('launch', 'config'):
    installed = os.path.join(share, 'fan_ros', name)
    if os.path.islink(installed):
        os.unlink(installed)
    shutil.rmtree(installed, ignore_errors=True)  # files since removed from the checkout go too
    for folder, folders, files in os.walk(os.path.join(root, name)):
        folders[:] = [f for f in folders if f != '__pycache__']
        for file in files:
            source = os.path.join(folder, file)
            link(source, os.path.join(installed, os.path.relpath(source, os.path.join(root, name))))
PY
}

# ---- stamp: a hash over everything that shapes the venv ------------------------------------------------
inputs=(requirements/ros-jazzy.txt requirements/python.txt setup.py setup.cfg package.xml tools/bootstrap_venv.sh)
for f in "${inputs[@]}"; do [ -f "$f" ] || die "missing input file $ROOT/$f"; done
mapfile -t msg_files < <(find msg_specs -type f ! -name '*~' | LC_ALL=C sort)
[ "${#msg_files[@]}" -gt 0 ] || die "msg_specs/ is empty"
key=$( {
    # the base interpreter, the same whether or not .venv is active (its python3 reports the base prefix too),
    # so activating the venv does not look like a new interpreter and rebuild it
    "$BASE_PY" -c 'import sys; print(sys.version, sys.base_prefix)'
    for f in "${inputs[@]}" "${msg_files[@]}"; do printf '== %s\n' "$f"; cat "$f"; done
} | sha256sum | cut -d' ' -f1 )

if [ "${FAN_ROS_FORCE_BOOTSTRAP:-0}" != 1 ] && [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$key" ] \
    && [ -x "$VPY" ]; then
    link_into_venv
    log "up to date ($VENV)"
    exit 0
fi
start=$SECONDS

# ---- 1. the venv ------------------------------------------------------------------------------------------
if [ -x "$VPY" ] && "$VPY" -c 'pass' >/dev/null 2>&1; then
    log "reusing $VENV"
else
    rm -rf "$VENV"
    log "creating $VENV with $("$BASE_PY" --version 2>&1)"
    "$BASE_PY" -m venv "$VENV" || die "python3 -m venv failed (Debian: apt-get install python3-venv)"
fi
rm -f "$STAMP"
# pip warns about every package the machine's extra file:// indexes lack; drop just those lines.
pip_() {
    "$VPY" -m pip --disable-pip-version-check "$@" \
        2> >(grep -v --line-buffered 'is ignored: it is neither a file nor a directory' >&2)
}
log "upgrading pip"
pip_ install -q --upgrade pip

# ---- 2. requirements, one resolver run so numpy==1.26.4 binds the ROS wheels too --------------------------
log "installing requirements/ros-jazzy.txt + requirements/python.txt"
pip_ install -q -r requirements/ros-jazzy.txt -r requirements/python.txt \
    || die "pip could not install the requirement files (see pip's message above)"

# ---- 3. fix-up of the ROS wheels' rosidl python export files ---------------------------------------------
# They hard-code their build machine's /opt/python/cp311-cp311/include/python3.11 and its numpy include dir.
log "fixing up *__rosidl_generator_pyExport.cmake include paths"
"$VPY" - "$VENV" <<'PY'
import glob, os, re, sys, sysconfig
import numpy

venv = sys.argv[1]
py_inc = sysconfig.get_paths()['include']
np_inc = numpy.get_include()
if not os.path.isfile(os.path.join(py_inc, 'Python.h')):
    sys.exit(f'bootstrap_venv: ERROR: no Python.h in {py_inc} (install the python3.11 development headers)')
py_re = re.compile(r'/opt/python/[^;"\s]*/include/python3\.\d+')
np_re = re.compile(r'[^;"\s]*/numpy/(?:_core|core)/include')
files = sorted(glob.glob(os.path.join(venv, 'share', '*', 'cmake', '*__rosidl_generator_pyExport.cmake')))
if not files:
    sys.exit('bootstrap_venv: ERROR: no *__rosidl_generator_pyExport.cmake under the venv: ROS wheels missing?')
changed = 0
for path in files:
    with open(path, encoding='utf-8') as f:
        text = f.read()
    new = np_re.sub(lambda m: np_inc, py_re.sub(lambda m: py_inc, text))
    if '/opt/python/' in new:
        sys.exit(f'bootstrap_venv: ERROR: {path} still names /opt/python/ after the fix-up')
    if new != text:
        with open(path, 'w', encoding='utf-8') as f:
            f.write(new)
        changed += 1
print(f'bootstrap_venv: {changed} of {len(files)} export files rewritten to {py_inc} and {np_inc}',
      file=sys.stderr)
PY

# ---- 4. build and install msg_specs (fan_ros_msgs) into the venv prefix ----------------------------------
log "building msg_specs/ (fan_ros_msgs) in $BUILD_DIR"
rm -rf "$BUILD_DIR"
mkdir -p "$BUILD_DIR"
(
    export VIRTUAL_ENV=$VENV
    export PATH=$VENV/bin:$PATH
    export AMENT_PREFIX_PATH=$VENV
    export CMAKE_PREFIX_PATH=$VENV
    unset PYTHONHOME
    cmake -S msg_specs -B "$BUILD_DIR" -Wno-dev \
        -DCMAKE_INSTALL_PREFIX="$VENV" \
        -DCMAKE_PREFIX_PATH="$VENV" \
        -DCMAKE_BUILD_TYPE=Release \
        -DBUILD_TESTING=OFF \
        -DPython3_EXECUTABLE="$VPY" \
        -DPython3_FIND_VIRTUALENV=ONLY \
        -DPYTHON_EXECUTABLE="$VPY" \
        >"$BUILD_DIR/configure.log" 2>&1 \
        || { tail -n 40 "$BUILD_DIR/configure.log" >&2; exit 1; }
    cmake --build "$BUILD_DIR" -j "$(nproc)" >"$BUILD_DIR/build.log" 2>&1 \
        || { grep -n -i -B2 -A8 'error' "$BUILD_DIR/build.log" | head -n 80 >&2; exit 1; }
    cmake --install "$BUILD_DIR" >"$BUILD_DIR/install.log" 2>&1 \
        || { tail -n 40 "$BUILD_DIR/install.log" >&2; exit 1; }
) || die "building msg_specs failed (logs: $BUILD_DIR/{configure,build,install}.log)"

# ---- 5. fan_ros itself, editable, laid out in the venv prefix like a colcon --symlink-install ------------
# An editable install gives the console scripts in .venv/bin but none of setup.py's data_files, so link
# them here: lib/fan_ros/<executable> (what `ros2 run` looks for), the ament index marker and
# share/fan_ros/{package.xml,launch,config} (what get_package_share_directory('fan_ros') finds).
# Keep this list in step with data_files in setup.py.
log "pip install -e ."
pip_ install -q --no-deps --no-build-isolation -e . || die "pip install -e . failed"
link_into_venv

# ament_index_python (get_package_share_directory, launch) needs AMENT_PREFIX_PATH, which a plain venv does
# not set: a .pth line puts the venv prefix first in it for every python started from this venv.
cat >"$("$VPY" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')/fan_ros_ament_prefix.pth" <<'PTH'
import os, sys; _p = os.environ.get('AMENT_PREFIX_PATH', ''); sys.prefix in _p.split(os.pathsep) or os.environ.__setitem__('AMENT_PREFIX_PATH', os.pathsep.join([sys.prefix] + [x for x in _p.split(os.pathsep) if x]))
PTH

# ---- 6. smoke check with no ROS environment at all, then the stamp ----------------------------------------
log "smoke check"
env -u AMENT_PREFIX_PATH -u CMAKE_PREFIX_PATH -u LD_LIBRARY_PATH -u PYTHONPATH -u ROS_DISTRO \
    -u _ROS_WHEELS_BOOTSTRAP_COMPLETE "$VPY" - <<'PY' || die "smoke check failed: the venv is not usable"
import numpy, rclpy, fan_ros, sim_bridge
from rclpy.serialization import deserialize_message, serialize_message
from fan_ros_msgs.msg import DimStats, HybridAction, NormStats
from fan_ros_msgs.srv import GetNormStats
assert numpy.__version__ == '1.26.4', numpy.__version__
msg = HybridAction(names=['left_joint1'], values=[0.25], normalized=False, stats_fingerprint='sha256:x')
back = deserialize_message(serialize_message(msg), HybridAction)
assert list(back.values) == [0.25] and back.names == ['left_joint1'], back
GetNormStats.Request(expected_fingerprint='')
from ament_index_python.packages import get_package_share_directory
for pkg in ('fan_ros', 'fan_ros_msgs', 'std_msgs'):
    get_package_share_directory(pkg)
PY
# say which torch build this is: the CPU one (requirements/python.txt's pin, from a local wheel folder or the
# PyTorch CPU index) or a CUDA one (what PyPI serves for the same pin on Linux x86_64, several GB)
"$VPY" -c 'import torch; cuda = torch.version.cuda; print("bootstrap_venv: torch", torch.__version__, "(CUDA " + cuda + " build)" if cuda else "(CPU build)")' >&2
printf '%s\n' "$key" >"$STAMP"
log "done in $((SECONDS - start)) s: $VENV"
