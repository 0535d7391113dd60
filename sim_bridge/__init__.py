"""sim_bridge: the PyBullet PiPER-X stand-in robot for fan_ros."""
