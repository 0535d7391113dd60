# A frozen normalization coordinate system (fan_ros/norm_stats@1), as served by stats_server.
std_msgs/Header header

# File format tag, e.g. "fan_ros/norm_stats@1".
string format

# sha256:... over the canonical names, q01, q99 and eps of both keys; identifies the coordinate system.
string fingerprint

# Which protocol produced the statistics: FAN, FAN-exp, ANS-I, ANS-II, ANS-III, ANS-IV.
string protocol

# Numerical-stability constant of the quantile normalization.
float64 eps

DimStats action
DimStats state

# Provenance (source bags with sha256, sample counts, created time, embodiment) as a JSON object.
string provenance_json

# Path of the statistics file the server loaded ("" when not from a file).
string source_path
