# The 14-D hybrid action of a PiPER-X bimanual robot:
# [left_joint1..left_joint6 (delta rad), left_gripper (absolute m),
#  right_joint1..right_joint6 (delta rad), right_gripper (absolute m)].
# Delta joints are relative to the measured joint position at the header stamp.
std_msgs/Header header

# Dimension names, in the order of `values` (see config/embodiment/piper_x_bimanual.yaml).
string[] names

# One value per name; physical units unless `normalized` is true.
float64[] values

# True when `values` are in the normalized coordinate system of `stats_fingerprint`.
bool normalized

# sha256:... fingerprint of the frozen statistics the action was produced or recorded under ("" = none).
string stats_fingerprint
