description: "A quarter car: no drum, the body's mass on the wheels (M g = their normal loads), car wheels (r 0.32 m, J 1.2 kg m^2)"
drum: {kind: quarter_car, spin_up_s: 0.1}
front: {radius_m: 0.32, inertia_kgm2: 1.2, normal_load_n: 4000.0}
rear: {radius_m: 0.32, inertia_kgm2: 1.2, normal_load_n: 3000.0}
