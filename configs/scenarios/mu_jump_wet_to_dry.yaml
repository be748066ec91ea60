description: "Mid-stop mu jump: wet drum turning dry after 8 m of braking distance"
period_ms: 5.0
duration_s: 20.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: wet_drum, rear: wet_drum}
surface_changes:
  - {at_m: 34.0, front: dry_drum, rear: dry_drum}
