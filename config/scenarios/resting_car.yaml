# Study 1 of Yang & Wu (2002), MODEL.md §8: one car at rest on track A, first wheelset 25 m
# from the left support of the 30 m span, under a record normalised to 80 gal lateral PGA.
name: resting_car
kind: resting
cars: 1                     # [-]
speed_kmh: 0.0              # [km/h] at rest
record: tcu068              # bundled name or a path (AT2, CWB, text)
pga_lateral_gal: 80.0       # [gal] lateral PGA; the vertical is scaled by the same factor
direction: lateral          # lateral | bidirectional (lateral + vertical)
arrival: start              # the whole record: its first sample arrives lead_in_s after the start
lead_in_s: 1.0              # [s] at static equilibrium before the record begins
first_wheelset_x_m: 25.0    # [m] first wheelset from the left support
duration_s: 0.0             # [s] 0 = to the end of the record
dt_s: 0.005                 # [s] MODEL.md §6
