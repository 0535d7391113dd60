"""Setup for the ament_python package fan_ros (and its sibling Python package sim_bridge).

The PyPI ROS 2 wheels (ros-jazzy-*) are deliberately NOT in install_requires: on a machine with ROS from apt
they would clash. tools/bootstrap_venv.sh installs them from requirements/ros-jazzy.txt instead.
"""
import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE_NAME = 'fan_ros'
HERE = os.path.dirname(os.path.abspath(__file__))


def tree_data_files(top: str) -> list[tuple[str, list[str]]]:
    """(share/fan_ros/<dir>, [files]) for every directory under `top` that holds files, recursively."""
    entries = []
    for dirpath, dirnames, filenames in os.walk(os.path.join(HERE, top)):
        dirnames[:] = sorted(d for d in dirnames if d != '__pycache__' and not d.startswith('.'))
        rel_dir = os.path.relpath(dirpath, HERE)
        files = sorted(os.path.join(rel_dir, f) for f in filenames if not f.startswith('.'))
        if files:
            entries.append((os.path.join('share', PACKAGE_NAME, rel_dir), files))
    return entries


setup(
    name=PACKAGE_NAME,
    version='0.1.0',
    description='Foresight Action Normalization (FAN) for ROS 2 robots, with a PyBullet PiPER-X stand-in',
    packages=find_packages(include=['fan_ros', 'fan_ros.*', 'sim_bridge', 'sim_bridge.*']),
    include_package_data=True,
    package_data={'sim_bridge': ['assets/*.urdf']},
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + PACKAGE_NAME]),
        ('share/' + PACKAGE_NAME, ['package.xml']),
        ('share/' + PACKAGE_NAME + '/launch', sorted(glob('launch/*.py'))),
        *tree_data_files('config'),
        # the interface definitions the bag readers decode with, for an install without the fan_ros_msgs package
        # (pip; fan_ros.bagio.typestore.msg_specs_dir looks there last)
        *tree_data_files('msg_specs/msg'), *tree_data_files('msg_specs/srv'),
    ],
    python_requires='>=3.10',
    # What the code imports, by distribution name (versions are pinned in requirements/python.txt, which the
    # bootstrap installs; test/tools/test_dependencies.py checks every import is declared here)
    install_requires=[
        'numpy',
        'pyyaml',
        'mcap',
        'zstandard',
        'lz4',
        'rosbags',
        'pyarrow',
        'tqdm',
        'matplotlib',
        'pillow',
    ],
    extras_require={
        'policy': ['torch', 'safetensors'],
        'sim': ['pybullet'],
        'serve': ['websockets', 'openpi-client'],
        'test': ['pytest', 'pytest-timeout', 'hypothesis', 'mcap-ros2-support'],
    },
    zip_safe=False,
    maintainer='fan_ros maintainers',
    maintainer_email='fan_ros@example.com',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'fan_ros = fan_ros.cli.main:main',
            # the nodes, one executable each (ros2 run fan_ros <name>; also `fan_ros run <name>`)
            'calibrate = fan_ros.nodes.calibrate:main',
            'stats_server = fan_ros.nodes.stats_server:main',
            'policy = fan_ros.nodes.policy:main',
            'teleop = fan_ros.nodes.teleop:main',
            'sim_bridge = sim_bridge.node:main',
        ],
    },
)
