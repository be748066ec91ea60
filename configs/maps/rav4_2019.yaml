# Signal map: a Toyota RAV4 2019 (TSS2) powertrain bus (opendbc toyota_nodsu_pt.dbc) as
# this project's sensor messages for the four-channel controller (dbc/abs_vehicle.dbc).
# The worked example of docs/replay-maps.md:
#   abs-node replay tests/data/rav4/rav4_2019_drive.log.gz --map configs/maps/rav4_2019.yaml \
#       --config configs/maps/vehicle_abs.yaml --out /tmp/rav4
dbc: ../../tests/data/rav4/toyota_nodsu_pt.dbc
channel: can0              # the log holds can0 and can1; the chassis signals are on can0
gaps: bridge               # the capture is lossy: bridge its gaps (live: let the node time out)
reference: {source: SPEED.SPEED, unit: km/h}     # the car's own vehicle speed, for comparison only
sources:                   # the DBC gives no GenMsgCycleTime: cycles are measured from the log
  WHEEL_SPEEDS: {timeout_ms: 100}                # 10 ms frames; the node steps on each
  VSC1S29: {checksum: {kind: toyota, signal: SM228}, timeout_ms: 150}   # 20 ms, gaps to 100 ms on the bus itself
  SPEED: {checksum: {kind: toyota, signal: CHECKSUM}}
messages:
  WHEEL_SPEEDS:
    trigger: WHEEL_SPEEDS
    signals:
      WheelSpeed_FL: {source: WHEEL_SPEEDS.WHEEL_SPEED_FL, unit: km/h}
      WheelSpeed_FR: {source: WHEEL_SPEEDS.WHEEL_SPEED_FR, unit: km/h}
      WheelSpeed_RL: {source: WHEEL_SPEEDS.WHEEL_SPEED_RL, unit: km/h}
      WheelSpeed_RR: {source: WHEEL_SPEEDS.WHEEL_SPEED_RR, unit: km/h}
      WheelQual_FL: {source: WHEEL_SPEEDS.WHEEL_SPEED_FL_FAULT}
      WheelQual_FR: {source: WHEEL_SPEEDS.WHEEL_SPEED_FR_FAULT}
      WheelQual_RL: {source: WHEEL_SPEEDS.WHEEL_SPEED_RL_FAULT}
      WheelQual_RR: {source: WHEEL_SPEEDS.WHEEL_SPEED_RR_FAULT}
  VEHICLE_MOTION:
    signals:
      AccelX: {source: VSC1S29.DVS0PCS, unit: m/s^2}
      AccelQual: {value: 0}
      DrumQual: {value: 0}
      DrumSpeed: {value: 0}
  BRAKE_STATUS:
    signals:                # no driver brake on this bus (adaptive cruise braked): the pedal stays off
      PedalSwitch: {value: 0}   # (BRAKE_MODULE.BRAKE_PRESSED reads 0; traction-control torque is not the pedal)
      MasterCylPressure: {value: 0}
      CaliperPressure_FL: {value: 0}
      CaliperPressure_FR: {value: 0}
      CaliperPressure_RL: {value: 0}
      CaliperPressure_RR: {value: 0}
