"""sim_bridge: the PyBullet PiPER-X stand-in robot for fan_ros.

`sim_bridge.world` is the simulated bimanual world with no ROS in it (offline tools use it directly);
`sim_bridge.node` is the thin rclpy node that puts the real driver's per-arm topics, four cameras and /clock
on top of it. Importing this package imports neither pybullet nor rclpy.
"""
