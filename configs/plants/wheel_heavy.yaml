description: "Heavy wheels, heavy loads: J 1.43 kg m^2 (b3 0.7), 8800 N; a 200 bar master cylinder to lock them"
front: {inertia_kgm2: 1.428, normal_load_n: 8800.0}
rear: {inertia_kgm2: 1.428, normal_load_n: 5800.0}
hydraulics: {master_max_bar: 200.0}
