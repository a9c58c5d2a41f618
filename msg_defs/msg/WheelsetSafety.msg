# Derailment safety indices per wheelset at one simulation step.
# Array index orders are those of ContactForces:
#   per wheelset (yq, level):  index = (car - 1) * wheelsets_per_car + (wheelset - 1)
#   per wheel (syq):           index = ((car - 1) * wheelsets_per_car + (wheelset - 1)) * 2 + side, side 0 left, 1 right
#   car and wheelset: their numbers from 1 (car 1 leads, wheelsets 1-4 front to rear), as every
#   output names them; the index itself is a 0-based array position.

uint8 LEVEL_SAFE = 0                  # YQ below the possible-derailment threshold
uint8 LEVEL_POSSIBLE_DERAILMENT = 1   # YQ above the possible-derailment threshold
uint8 LEVEL_DERAILMENT = 2            # YQ above the derailment threshold

string run_id                   # [-] the run this sample belongs to (RunInfo.run_id, a UUID); first field (read from the raw bytes by the recorder); consumers ignore other runs' samples
uint64 seq                      # [-] sample counter, consecutive from 0 (a gap = a lost message)
builtin_interfaces/Time stamp   # [s, ns] simulation time of the sample
float64 time_s                  # [s] simulation time of the sample (same instant as stamp)

uint32 cars                     # [-] number of cars in the train
uint32 wheelsets_per_car        # [-] wheelsets per car (4)

float64[] yq                    # [-] derailment index YQ per wheelset (dimensionless), index (car-1)*wheelsets_per_car+(wheelset-1)
float64[] syq                   # [-] per-wheel index (dimensionless), index order of ContactForces
uint8[] level                   # [-] per-wheelset safety level, one of the LEVEL_* constants

float64 max_yq_so_far           # [-] largest YQ of any wheelset since the start of the run
uint8 worst_level_so_far        # [-] worst LEVEL_* seen since the start of the run

# Signals of the running-safety criteria (vrbi_ros.engine.criteria) at this step, per wheel in
# the index order of ContactForces; the yq criterion's signal is yq above.
float64[] wheel_yq              # [-] each wheel's Y/Q, mean over the last wheel_yq_window_m of running (EN 14363); empty with the train at rest
float64[] yq_duration           # [-] each wheel's duration-weighted Y/Q: max over k of min(last k Y/Q) * min(k dt / T, 1)
float64[] unloading             # [-] each wheel's unloading ratio (Q0 - Q) / Q0, Q0 its load at t = 0
float64[] lift_off_s            # [s] time each wheel has been off the rail (V <= 0), 0 on it
# The criteria's running state, one element per criterion in the order of
# DerailmentStatus.criteria (yq, wheel_yq, yq_duration, unloading, lift_off).
float64[] criteria_peak_so_far  # [-, s: the criterion's unit] largest signal since the start (NaN: not applicable)
bool[] criteria_exceeded_so_far # [-] the criterion has been exceeded since the start
