description: "Ideal wheel-speed sensors: the true speed at each reading, quantised by the DBC only"
sensors: {wheel_speed: {model: ideal}}
