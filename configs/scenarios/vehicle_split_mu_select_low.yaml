description: "The car (sedan) from 35 mph on split mu (left dry asphalt, right wet concrete), rear axle select-low"
plant_preset: sedan
period_ms: 5.0
duration_s: 15.0
initial_speed_mps: 15.65
pedal: {apply_at_s: 1.0, ramp_s: 0.05}
surfaces: {left: dry_asphalt, right: wet_concrete}
# the car's contract and its rear brakes (8 N m/bar, the sedan preset's)
controller: {dbc: dbc/abs_vehicle.dbc, rear: {brake_gain_nm_per_bar: 8.0}, controller: {rear_select_low: true}}
