description: "Paper Fig. 8: the car (sedan) on wet concrete from 35 mph, 5 ms, all four wheels under ABS"
plant_preset: sedan
period_ms: 5.0
duration_s: 15.0
initial_speed_mps: 15.65     # 35 mph
pedal: {apply_at_s: 1.0, ramp_s: 0.05}   # the full pedal (200 bar) locks all four wheels without ABS
surfaces: {front: wet_concrete, rear: wet_concrete}
# the car's contract and its rear brakes (8 N m/bar, the sedan preset's)
controller: {dbc: dbc/abs_vehicle.dbc, rear: {brake_gain_nm_per_bar: 8.0}}
