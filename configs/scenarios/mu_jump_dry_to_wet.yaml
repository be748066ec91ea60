description: "Mid-stop mu jump: dry drum, sprayed wet (both wheels) 1.0 s after the pedal"
period_ms: 5.0
duration_s: 20.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
surface_changes:
  - {at_s: 2.5, front: wet_drum, rear: wet_drum}
