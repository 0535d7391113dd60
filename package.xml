<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fan_ros</name>
  <version>0.1.0</version>
  <description>
    Foresight Action Normalization (FAN) on ROS 2: calibrate once while teleoperating, freeze percentile
    statistics, and give training, replay and deployment one fingerprinted action coordinate system.
    Includes the PyBullet PiPER-X stand-in robot (sim_bridge).
  </description>
  <maintainer email="fan_ros@example.com">fan_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS packages the code imports -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>fan_ros_msgs</exec_depend>
  <!-- Python libraries with rosdep keys -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <!-- Python libraries rosdep has no key for: mcap, rosbags, pyarrow, torch, safetensors, pybullet, websockets,
       openpi-client (pinned in requirements/python.txt; setup.py declares them). On a ROS install:
       pip install -r requirements/python.txt before colcon build. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
