description: "The car (sedan) on wet concrete from 35 mph without control (law none): all four wheels lock"
plant_preset: sedan
period_ms: 5.0
duration_s: 15.0
initial_speed_mps: 15.65
pedal: {apply_at_s: 1.0, ramp_s: 0.05}
surfaces: {front: wet_concrete, rear: wet_concrete}
controller:
  dbc: dbc/abs_vehicle.dbc
  rear: {brake_gain_nm_per_bar: 8.0}
  controller: {law: none}
