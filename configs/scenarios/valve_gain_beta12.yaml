description: "Fast valves: orifices enlarged so beta = ga/ga_hat is about 1.2 on the front wheel"
period_ms: 5.0
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
plant:
  hydraulics: {apply_coeff: 270.0, release_coeff: 240.0}
