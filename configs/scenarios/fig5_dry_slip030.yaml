description: "Paper Fig. 5: dry drum, target slip 0.3 (beyond the peak at 0.1, negative mu slope): the slip oscillates"
period_ms: 5.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
controller:
  front: {target_slip: -0.30}
  rear: {target_slip: -0.30}
