description: "Noisy wheel-speed sensors: the true speed plus 0.3 rad/s RMS"
sensors: {wheel_speed: {model: noisy, noise_rad_s_rms: 0.3}}
