<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>fan_ros_msgs</name>
  <version>0.1.0</version>
  <description>
    Messages and services of fan_ros (Foresight Action Normalization on ROS 2): the 14-D hybrid action,
    frozen normalization statistics and the service that serves them. Single source of truth for the wire,
    the MCAP schemas and the offline typestore.
  </description>
  <maintainer email="fan_ros@example.com">fan_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
