description: >-
  Dry stop, target slip 0.1; mid-stop the node's CAN controller reports error-warning,
  error-passive, then bus-off (error frames, as canerrsim makes them) and restarts 0.5 s
  later. Expected: control goes on through warning and passive; bus-off is FAULT BUS_OFF
  with passive valves (base braking) within one period; after the restart the node
  re-synchronises its counters and, FAULT being latched, returns to READY once at
  standstill with the pedal released.
duration_s: 9.0
end: duration
pedal: {apply_at_s: 1.5, ramp_s: 0.05, release_at_s: 7.5}
faults:
  - {kind: bus_error, at_s: 1.95, conditions: [TxWarning, TxErrorCount=96]}
  - {kind: bus_error, at_s: 2.15, conditions: [TxPassive, TxErrorCount=128]}
  - {kind: bus_error, at_s: 2.3, conditions: [BusOff]}
  - {kind: bus_error, at_s: 2.8, conditions: [Restarted]}
expect_faults: [BUS_OFF]
