description: "40 s low-mu stops with a +-0.02 g accelerometer bias on every member: the speed estimate at the ABS exit"
members: [drum, quarter_car, wheel_light, wheel_heavy, rate_0p1, rate_0p3, rate_1, rate_3, rate_10, rate_25,
          lag_0, lag_20, latency_2ms, sensor_ideal, sensor_noisy, sensor_dropout,
          accel_bias_p03, accel_bias_m03, accel_10hz, accel_100hz, paper_ideal]
laws: [robust]
seeds: [1]
constants: identified
# the target slip found on the road (abs_node.peakseek); every law with a target gets it
controller: {controller: {peak_seeking: {enabled: true}}}
scenarios:
  # mu 0.08 from 30 m/s: about 40 s of ABS control; the bias replaces the member's own
  low_mu_bias_p02: {initial_speed_mps: 30.0, duration_s: 90.0, pedal: {apply_at_s: 1.0}, plant: {sensors: {accel: {bias_g: 0.02}}},
                    surfaces: {front: {model: peak, params: [0.1, 0.08]}, rear: {model: peak, params: [0.1, 0.08]}}}
  low_mu_bias_m02: {initial_speed_mps: 30.0, duration_s: 90.0, pedal: {apply_at_s: 1.0}, plant: {sensors: {accel: {bias_g: -0.02}}},
                    surfaces: {front: {model: peak, params: [0.1, 0.08]}, rear: {model: peak, params: [0.1, 0.08]}}}
