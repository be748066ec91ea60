description: "10 s in real time (as realtime_10s) with authenticated valve commands (SecOC style, demo key)"
period_ms: 5.0
duration_s: 10.0
end: duration
initial_speed_mps: 17.88
pedal: {apply_at_s: 1.5, ramp_s: 0.05}
surfaces: {front: dry_drum, rear: dry_drum}
# both nodes: VALVE_CMD is followed by VALVE_CMD_AUTH; the plant applies only verified commands
controller:
  security: {authenticate_commands: true, key_file: configs/keys/demo_cmd.key}
plant:
  security: {authenticate_commands: true, key_file: configs/keys/demo_cmd.key}
