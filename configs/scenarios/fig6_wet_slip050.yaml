description: "Paper Fig. 6: wet drum (peak mu about 0.1), target slip 0.5: tight control, smooth pressure"
period_ms: 5.0
duration_s: 30.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: wet_drum, rear: wet_drum}
controller:
  front: {target_slip: -0.50}
  rear: {target_slip: -0.50}
