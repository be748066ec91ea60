description: "Paper Fig. 6 reference: wet drum without control: the wheels lock at once"
period_ms: 5.0
duration_s: 30.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: wet_drum, rear: wet_drum}
controller:
  controller: {law: none}
