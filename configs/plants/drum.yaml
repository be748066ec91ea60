description: "The paper's test cell: a drum with half a midsize car's inertia, PWM solenoid valves (4-24 N m/ms at full duty), 48-tooth sensors"
