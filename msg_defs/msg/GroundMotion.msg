# Ground (free-field / support) motion applied to the bridge at one simulation step.
# Frame: REP 103, x along the track in the direction of travel, y to the left, z up.
# Time stamps are simulation time, not wall-clock time.

uint64 seq                           # [-] sample counter, consecutive from 0 (a gap = a lost message)
builtin_interfaces/Time stamp        # [s, ns] simulation time of the sample
float64 time_s                       # [s] simulation time of the sample (same instant as stamp)

geometry_msgs/Vector3 acceleration   # [m/s^2] ground acceleration (x, y, z REP 103)
geometry_msgs/Vector3 velocity       # [m/s] ground velocity (x, y, z REP 103)
geometry_msgs/Vector3 displacement   # [m] ground displacement (x, y, z REP 103)
