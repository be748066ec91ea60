# Brake test cell emulator (plant-node run --config configs/plant.yaml --scenario ...).
# Every key is optional; the values shown are the defaults. Units are in the names.
drum:
  inertia_kgm2: 270.0       # at radius 0.6 m: 750 kg at the surface, half a 1500 kg car
  radius_m: 0.6
  drag_constant_n: 0.0
  drag_quadratic_n_per_mps2: 0.0
  spin_up_s: 0.1
front:
  normal_load_n: 4400.0
  radius_m: 0.30
  inertia_kgm2: 0.714       # b3 = 1/Jw = 1.4
  viscous_nms: 0.05
  brake_gain_nm_per_bar: 12.0
  surface: dry_drum
rear:
  normal_load_n: 2900.0
  radius_m: 0.30
  inertia_kgm2: 0.714
  viscous_nms: 0.05
  brake_gain_nm_per_bar: 7.0
  surface: dry_drum
hydraulics:
  master_max_bar: 120.0
  apply_coeff: 180.0        # bar/s per sqrt(bar)
  release_coeff: 190.0
  check_valve_coeff: 300.0
  laminar_bar: 0.5
  valve_bandwidth_hz: 40.0
  pwm_frequency_hz: 200.0
  failsafe_cycles: 3
sensors:
  wheel_speed: {teeth: 48, edges_per_tooth: 2, tooth_error_rms: 0.002, jitter_us: 2.0}
  accel: {noise_g_rms: 0.002, bias_g: 0.0, resolution_g: 0.001, bandwidth_hz: 30.0, range_g: 3.0}
  drum_noise_mps_rms: 0.002
  pressure_noise_bar_rms: 0.05
substep_ms: 0.1
timing:
  lockstep_wait_ms: 2000.0
  command_latency_ms: 0.0
security:                  # accept only authenticated valve commands (the controller's key)
  authenticate_commands: false
  # key_file: /etc/abs-node/cmd.key
