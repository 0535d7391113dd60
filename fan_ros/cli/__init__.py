"""The `fan_ros` command."""
