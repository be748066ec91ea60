description: "Accelerometer bias -0.03 g"
sensors: {accel: {bias_g: -0.03}}
