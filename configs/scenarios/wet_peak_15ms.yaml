description: "Wet drum, target at the curve's peak, control period 15 ms"
period_ms: 15.0
duration_s: 30.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: wet_drum, rear: wet_drum}
controller:
  front: {target_slip: -0.107}
  rear: {target_slip: -0.107}
