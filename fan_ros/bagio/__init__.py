"""Bags and datasets: MCAP and rosbag2 reading (per message, or a chunk at a time for the statistics' topics),
writing and recovery, LeRobot datasets read by their feature names and written from demonstration bags, and the
statistics of all of them (fan_ros.core's, exact)."""
