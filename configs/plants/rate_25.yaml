description: "Pressure-rate hydraulics, 25 N m/ms at full duty, 4 ms solenoid lag"
hydraulics: {model: rate, apply_rate_nm_per_ms: 25, release_rate_nm_per_ms: 25, lag_ms: 4.0}
