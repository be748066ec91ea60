description: "Wet drum, target at the curve's peak (slip 0.107), estimated speed: the efficiency goal"
period_ms: 5.0
duration_s: 30.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: wet_drum, rear: wet_drum}
controller:
  front: {target_slip: -0.107}
  rear: {target_slip: -0.107}
