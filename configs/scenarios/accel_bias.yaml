description: "Dry stop with a 0.02 g accelerometer bias: the estimator learns it while rolling free"
period_ms: 5.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
plant:
  sensors: {accel: {bias_g: 0.02}}
