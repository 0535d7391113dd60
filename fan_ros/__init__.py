"""fan_ros: Foresight Action Normalization (FAN) on ROS 2 robots."""
