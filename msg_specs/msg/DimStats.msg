# Per-dimension statistics of one key (action or state) of a frozen FAN statistics file.
string[] names
float64[] q01
float64[] q99
float64[] mean
float64[] std
float64[] min
float64[] max
# Number of samples each dimension was estimated from.
uint64 count
