description: "Pressure-rate hydraulics, 10 N m/ms, no solenoid lag"
hydraulics: {model: rate, apply_rate_nm_per_ms: 10.0, release_rate_nm_per_ms: 10.0, lag_ms: 0.0}
