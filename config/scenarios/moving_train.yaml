# Study 2 of Yang & Wu (2002), MODEL.md §8: 15 identical cars at 200 km/h; the ground motion's
# strong part (5 % Arias-intensity onset) arrives as the head of the train enters the bridge.
name: moving_train
kind: moving
cars: 15                    # [-]
speed_kmh: 200.0            # [km/h]
record: tcu068              # bundled name or a path
pga_lateral_gal: 80.0       # [gal]
direction: lateral          # lateral | bidirectional
arrival: onset              # record time at the bridge entry: 5 % Arias onset (MODEL.md §4 default)
arrival_offset_s: 0.0       # [s] shift of the record against the entry
lead_in_s: 1.0              # [s] travel at static start before the head enters the bridge (55.6 m)
after_bridge_s: 0.5         # [s] the run continues after the tail leaves the bridge
duration_s: 0.0             # [s] 0 = automatic
dt_s: 0.005                 # [s]
