description: "5 % of the wheel-speed frames lost"
sensors: {dropout: 0.05}
