description: "a small campaign (four members, two scenarios, two laws) for tests and a first look"
members: [drum, rate_1, rate_10, paper_ideal]
rate_axis: [rate_1, rate_10, drum, paper_ideal]
laws: [robust, bang_bang]
seeds: [1]
constants: identified
scenarios:
  peak010_mu06: {initial_speed_mps: 17.88, pedal: {apply_at_s: 1.0}, surfaces: {front: dry_drum, rear: dry_drum}}
  peak010_mu01: {initial_speed_mps: 10.0, duration_s: 20.0, pedal: {apply_at_s: 1.0}, surfaces: {front: wet_drum, rear: wet_drum}}
