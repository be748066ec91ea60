description: "Pressure-rate hydraulics, 10 N m/ms, 20 ms solenoid lag"
hydraulics: {model: rate, apply_rate_nm_per_ms: 10.0, release_rate_nm_per_ms: 10.0, lag_ms: 20.0}
