description: "The paper's idealisation: the actuator a pure integrator (Ga = ga/s, 14 N m/ms: beta 0.7 for ga_hat 20), no lag, ideal sensors, no latency"
hydraulics: {model: rate, apply_rate_nm_per_ms: 14.0, release_rate_nm_per_ms: 14.0, lag_ms: 0.0}
sensors: {wheel_speed: {model: ideal}, accel: {noise_g_rms: 0.0, bandwidth_hz: 1000.0}, pressure_noise_bar_rms: 0.0, drum_noise_mps_rms: 0.0}
