description: "every law on every member of the plant family"
members: [drum, quarter_car, wheel_light, wheel_heavy, rate_0p1, rate_0p3, rate_1, rate_3, rate_10, rate_25,
          lag_0, lag_20, latency_2ms, sensor_ideal, sensor_noisy, sensor_dropout,
          accel_bias_p03, accel_bias_m03, accel_10hz, accel_100hz, paper_ideal]
rate_axis: [rate_0p1, rate_0p3, rate_1, rate_3, rate_10, rate_25, drum, paper_ideal, lag_0, lag_20, latency_2ms,
            quarter_car, wheel_light, wheel_heavy, sensor_ideal, sensor_noisy, sensor_dropout,
            accel_bias_p03, accel_bias_m03, accel_10hz, accel_100hz]
laws: [robust, bang_bang, rule_based, smc]
seeds: [1, 2, 3]
constants: identified
# the target slip found on the road (abs_node.peakseek); every law with a target gets it
controller: {controller: {peak_seeking: {enabled: true}}}
scenarios:
  # straight stops from 40 mph on tyres whose peaks span slip 0.05-0.25 and mu 0.1-1.2
  # mu 1.2 takes more than a 120 bar master cylinder gives: a pedal of 200 bar, so the wheels reach the peak
  peak005_mu12: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0, pressure_bar: 200.0}, surfaces: {front: {model: peak, params: [0.05, 1.2]}, rear: {model: peak, params: [0.05, 1.2]}}}
  peak010_mu06: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: dry_drum, rear: dry_drum}}
  peak020_mu08: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: {model: peak, params: [0.2, 0.8]}, rear: {model: peak, params: [0.2, 0.8]}}}
  peak025_mu03: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: {model: peak, params: [0.25, 0.3]}, rear: {model: peak, params: [0.25, 0.3]}}}
  peak010_mu01: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: wet_drum, rear: wet_drum}}
  # mu jumps mid-stop
  jump_dry_wet: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: dry_drum, rear: dry_drum},
                 surface_changes: [{at_s: 1.8, front: wet_drum, rear: wet_drum}]}
  jump_wet_dry: {initial_speed_mps: 17.88, duration_s: 40.0, pedal: {apply_at_s: 1.0}, surfaces: {front: wet_drum, rear: wet_drum},
                 surface_changes: [{at_s: 3.0, front: dry_drum, rear: dry_drum}]}
  # a long stop: low mu from high speed (about 35 s)
  long_low_mu: {initial_speed_mps: 30.0, duration_s: 80.0, pedal: {apply_at_s: 1.0}, surfaces: {front: {model: peak, params: [0.1, 0.1]}, rear: {model: peak, params: [0.1, 0.1]}}}
