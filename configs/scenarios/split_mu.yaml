description: "Front and rear on different surfaces: front dry drum, rear wet drum"
period_ms: 5.0
duration_s: 20.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: wet_drum}
