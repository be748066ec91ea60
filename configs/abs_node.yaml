# ABS controller node (abs-node run --config configs/abs_node.yaml).
# Every key is optional; the values shown are the defaults. Units are in the names.
period_ms: 5.0              # control period dt
clock: wall                 # wall: monotonic clock, step on WHEEL_SPEEDS; sim: step on SIM_TIME (lock-step)
deadline_ms: 2.0            # command later than this after its trigger = late cycle

front:
  radius_m: 0.30
  brake_gain_nm_per_bar: 12.0
  target_slip: -0.10        # lambdaT while braking (the paper's sign: negative)
  spin_target_slip: 0.10    # lambdaT in antispin
rear:
  radius_m: 0.30
  brake_gain_nm_per_bar: 7.0
  target_slip: -0.10
  spin_target_slip: 0.10

controller:
  law: robust               # robust | smc | smc_minor_loop | smc_boundary_layer | rule_based | none
  b3_hat: 1.4               # the paper's setting, 1/(kg m^2)
  ga_hat_nm_per_ms: 20.0    # the paper's setting
  kv_dt: optimal            # (2 - beta)/beta at the top of beta_range (Eq. 15); or a number
  beta_range: [0.2, 1.2]
  actuator:
    model: integrator_ramp  # integrator (Eq. 10b as printed) | integrator_ramp | integrator_lag
    lag_ms: 4.0
  measurement_delay: 0.5     # periods; commissioning adds the valves' dead time
  slip_filter: 0.5          # low-pass factor per period; commissioning sets it from the sensor noise
  slip_filter_speed_mps: null  # the speed slip_filter was sized at (commissioning: its drum's); above it the factor falls as 1/speed
  wheel_edges_per_rev: 96
  smc_gain: 25.0
  boundary_layer: 0.05
  supply_bar: 0.0           # pump pressure for antispin (0: antispin off)
  peak_seeking:             # the target slip found on the road (README "The controller")
    enabled: false          # the paper's experiments hold a fixed target; the campaigns turn it on
    dither: 0.08            # share of the target, a sine at dither_hz
    dither_hz: 5.0
    rate_per_s: 0.5
    slip_range: [0.04, 0.35]

activation:
  slip_fraction: 0.5
  wheel_decel_g: 4.0
  min_speed_mps: 2.0
  antispin: true

estimator:
  source: estimator         # estimator (wheels + accelerometer) | drum (test cell reference)
  accel_lag_ms: 5.3

supervisor:
  recovery: latched

security:                   # authenticated valve commands, SecOC style (README "Spoofed frames")
  authenticate_commands: false
  # key_file: /etc/abs-node/cmd.key        # the same key for the plant
  # freshness_file: /var/lib/abs-node/freshness

wire:
  timeout_cycles: 3
  max_fail: 5
  max_delta_counter: 1

# bus: {interface: socketcan, channel: can0}   # unset: python-can's config, then auto
