description: "The test cell with 2 ms from the sensor frame to the command taking effect"
timing: {command_latency_ms: 2.0}
