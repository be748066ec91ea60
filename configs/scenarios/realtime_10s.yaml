description: "10 s in real time: a dry stop from 40 mph at the peak slip, then standing; for latency and deadline figures"
period_ms: 5.0
duration_s: 10.0
end: duration
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
