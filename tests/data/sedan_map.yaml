# Signal map: the frames of tests/data/sedan.dbc as this project's sensor messages.
dbc: sedan.dbc
period_ms: 10.0
# (no checksum or alive counter on that bus: no sources: checks)
messages:
  WHEEL_SPEEDS:
    message: WHEEL_SPEEDS
    signals:
      WheelSpeed_F: {source: WHEEL_SPEED_FL, scale: 0.925926}   # km/h -> rad/s at r = 0.3 m: 1/3.6/0.3
      WheelSpeed_R: {source: WHEEL_SPEED_RL, scale: 0.925926}
      WheelQual_F: {value: 0}
      WheelQual_R: {value: 0}
  VEHICLE_MOTION:
    message: KINEMATICS
    signals:
      AccelX: {source: ACCEL_X, scale: 0.1019716}                # m/s^2 -> g
      AccelQual: {value: 0}
      DrumQual: {value: 0}
      DrumSpeed: {value: 0}
  BRAKE_STATUS:
    message: BRAKE
    signals:
      PedalSwitch: {source: BRAKE_PRESSED}
      MasterCylPressure: {source: BRAKE_PRESSURE}
      CaliperPressure_F: {value: 0}
      CaliperPressure_R: {value: 0}
