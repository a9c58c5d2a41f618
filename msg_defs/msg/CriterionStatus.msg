# One running-safety criterion of the run so far (vrbi_ros.engine.criteria), an element of
# DerailmentStatus.criteria.  A criterion turns the (low-pass filtered) wheel forces into a
# signal per wheel or per wheelset; it is exceeded when its signal rises above the limit.
# Places: car and wheelset by number, from 1 at the head of the train / the front of the car, as
# in every output (in the arrays of ContactForces and WheelsetSafety that wheelset is at index
# (car - 1) * wheelsets_per_car + (wheelset - 1)); side as in ContactForces (0 left, 1 right), or
# SIDE_WHEELSET for a criterion of the whole wheelset (yq).
# Absent values: NaN in a float64, 0 in a place's integers (has_peak, peak_located and
# exceeded say which values are present).

uint8 SIDE_LEFT = 0          # the left (+y) wheel
uint8 SIDE_RIGHT = 1         # the right (-y) wheel
uint8 SIDE_WHEELSET = 2      # both wheels: the criterion's signal is one per wheelset

string name                  # [-] yq, wheel_yq, yq_duration, unloading or lift_off (vrbi_ros.engine.criteria.CRITERIA)
string unit                  # [-] unit of limit and peak: "-" (dimensionless) or "s"
float64 limit                # [unit] exceeded when the signal rises above it
string standard              # [-] the rule and the standard it follows
string[] parameter_names     # [-] further settings: window_m (wheel_yq), duration_s (yq_duration), derailment_limit (yq)
float64[] parameter_values   # [m, s or -, as named] values of parameter_names, same order
bool applicable              # [-] false when the run cannot be judged by it (wheel_yq with the train at rest)
string note                  # [-] why it is not applicable; "" otherwise

bool has_peak                # [-] a sample has been judged (false: peak is NaN, nothing located)
float64 peak                 # [unit] largest signal so far (NaN: none)
bool peak_located            # [-] the peak has a place (false e.g. for lift_off while every wheel stayed on the rail)
uint32 peak_car              # [-] number (from 1) of the car of the peak; 0 when not located
uint32 peak_wheelset         # [-] number (from 1, within the car) of the wheelset of the peak; 0 when not located
uint8 peak_side              # [-] SIDE_* of the peak
float64 peak_time_s          # [s] simulation time of the peak (NaN: not located)
float64 peak_x_m             # [m] position of that wheelset along the track (x) at the peak (NaN: unknown)

bool exceeded                # [-] the signal has risen above the limit
uint32 first_car             # [-] number (from 1) of the car where it first did; 0 when not exceeded
uint32 first_wheelset        # [-] number (from 1, within the car) of the wheelset where it first did; 0 when not exceeded
uint8 first_side             # [-] SIDE_* where it first did
float64 first_time_s         # [s] simulation time it first did (NaN: not exceeded)
float64 first_x_m            # [m] position of that wheelset along the track (x) then (NaN: not exceeded or unknown)
