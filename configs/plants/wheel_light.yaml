description: "Light wheels, light loads: J 0.36 kg m^2 (b3 2.8), 2200 N"
front: {inertia_kgm2: 0.357, normal_load_n: 2200.0}
rear: {inertia_kgm2: 0.357, normal_load_n: 1450.0}
