description: "Dry drum, target at the curve's peak, control period 15 ms: the 15 ms efficiency goal"
period_ms: 15.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
controller:
  front: {target_slip: -0.100}
  rear: {target_slip: -0.100}
