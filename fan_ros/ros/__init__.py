"""rclpy glue only: message <-> numpy conversion, QoS profiles, parameters, the MCAP recorder."""
