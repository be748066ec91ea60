description: "Accelerometer with a 10 Hz bandwidth"
sensors: {accel: {bandwidth_hz: 10.0}}
