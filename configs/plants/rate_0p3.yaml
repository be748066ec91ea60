description: "Pressure-rate hydraulics, 0.3 N m/ms at full duty, 4 ms solenoid lag"
hydraulics: {model: rate, apply_rate_nm_per_ms: 0.3, release_rate_nm_per_ms: 0.3, lag_ms: 4.0}
