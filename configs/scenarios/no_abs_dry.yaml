description: "Dry drum, full pedal, no ABS (valves passive): both wheels lock"
period_ms: 5.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
controller:
  controller: {law: none}
