description: "Accelerometer with a 100 Hz bandwidth"
sensors: {accel: {bandwidth_hz: 100.0}}
