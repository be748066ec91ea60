description: "Dry drum at the peak with the drum (test cell reference) as vehicle speed instead of the estimate"
period_ms: 5.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
controller:
  estimator: {source: drum}
