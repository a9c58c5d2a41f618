# Wheel-rail contact forces of the whole train at one simulation step.
# Frame: REP 103, x along the track in the direction of travel, y to the left, z up.
#
# Index order of the per-wheel arrays (vertical_force_n, lateral_force_n):
#   index = ((car - 1) * wheelsets_per_car + (wheelset - 1)) * 2 + side   (a 0-based array position)
#   car      = 1 .. cars, the car's number from 1 at the head of the train (as every output names it)
#   wheelset = 1 .. wheelsets_per_car, the wheelset's number from 1 at the front of the car
#   side     = 0 left (+y), 1 right (-y)
#   length   = cars * wheelsets_per_car * 2
# Index order of the per-wheelset array (wheelset_position_m):
#   index = (car - 1) * wheelsets_per_car + (wheelset - 1),  length = cars * wheelsets_per_car
# Sign conventions:
#   vertical_force_n > 0 : compression, the rail pushes the wheel up (+z); <= 0 means wheel unloading/lift.
#   lateral_force_n  > 0 : force on the wheel along +y (to the left), REP 103.

string run_id                   # [-] the run this sample belongs to (RunInfo.run_id, a UUID); first field (read from the raw bytes by the recorder); consumers ignore other runs' samples
uint64 seq                      # [-] sample counter, consecutive from 0 (a gap = a lost message)
builtin_interfaces/Time stamp   # [s, ns] simulation time of the sample
float64 time_s                  # [s] simulation time of the sample (same instant as stamp)

uint32 cars                     # [-] number of cars in the train
uint32 wheelsets_per_car        # [-] wheelsets per car (4)

float64[] vertical_force_n      # [N] vertical contact force per wheel, index order above
float64[] lateral_force_n       # [N] lateral contact force per wheel, index order above
float64[] wheelset_position_m   # [m] position of each wheelset along the track (x), index (car-1)*wheelsets_per_car+(wheelset-1)
