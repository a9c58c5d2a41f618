# Latched summary of the derailment safety of the run (publish with transient_local durability).
# Published when the status changes - at the first sample, when the worst level changes, when a
# running-safety criterion is exceeded for the first time - and once at the end; seq counts them.
# Level constants are those of WheelsetSafety (LEVEL_SAFE=0, LEVEL_POSSIBLE_DERAILMENT=1, LEVEL_DERAILMENT=2).
# Cars and wheelsets are named by number from 1, as in every output (car 1 leads, wheelsets 1-4
# front to rear); 0 names none (before the first sample). In the arrays of WheelsetSafety that
# wheelset is at index (car - 1) * wheelsets_per_car + (wheelset - 1).

uint8 LEVEL_SAFE = 0                  # YQ below the possible-derailment threshold
uint8 LEVEL_POSSIBLE_DERAILMENT = 1   # YQ above the possible-derailment threshold
uint8 LEVEL_DERAILMENT = 2            # YQ above the derailment threshold

string run_id                   # [-] the run this status belongs to (RunInfo.run_id, a UUID); first field, so a recorder reads it from the raw bytes
builtin_interfaces/Time stamp   # [s, ns] simulation time when max_yq occurred
float64 time_s                  # [s] simulation time when max_yq occurred (same instant as stamp)
uint8 level                     # [-] worst LEVEL_* seen so far
float64 max_yq                  # [-] largest YQ of any wheelset so far (dimensionless)
uint32 car                      # [-] number of the car of the wheelset with max_yq, from 1 at the head of the train (0: none yet)
uint32 wheelset                 # [-] number of that wheelset within its car, from 1 at the front of the car (0: none yet)
float64 current_time_s          # [s] simulation time at which this status was published
bool jump_detected              # [-] true once any wheel's vertical force V <= 0 was seen (wheel lift / jump)
uint64 seq                      # [-] sequence number of status changes, consecutive from 0

# Running-safety criteria beside YQ (vrbi_ros.engine.criteria; limits from RunInfo.criteria_json).
CriterionStatus[] criteria      # [-] every criterion so far: limit, peak (where, when), first exceedance; order of CRITERIA
string tripped_first            # [-] the criterion exceeded first ("" while none is; a tie goes to the earlier in criteria)
float64 tripped_first_time_s    # [s] simulation time it was first exceeded (NaN while none is)
