description: "Pressure-rate hydraulics, 0.1 N m/ms at full duty, 4 ms solenoid lag"
hydraulics: {model: rate, apply_rate_nm_per_ms: 0.1, release_rate_nm_per_ms: 0.1, lag_ms: 4.0}
