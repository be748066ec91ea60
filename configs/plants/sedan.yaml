description: "The paper's Fig. 8 car: a 1500 kg front-drive sedan (Buick C-car class) on the road, the test cell's brake hardware (PWM inlet/outlet valves, calipers, 48-tooth sensors) on all four wheels, rear proportioning"
kind: vehicle
dbc: dbc/abs_vehicle.dbc
hydraulics: {master_max_bar: 200.0}   # the pedal of a panic stop: locks all four wheels on dry asphalt without ABS
vehicle:
  mass_kg: 1500.0
  wheelbase_m: 2.8
  cg_height_m: 0.55
  front_static_share: 0.6      # 8826 N on the front axle, 5884 N on the rear at rest
  track_m: 1.5
  yaw_inertia_kgm2: 2500.0
  yaw_model: true
  yaw_min_speed_mps: 3.0
  rolling_resistance: 0.0
  drag_quadratic_n_per_mps2: 0.4   # 0.5 * 1.2 kg/m^3 * Cd 0.33 * 2.0 m^2
  hold_speed_until_pedal: true
  proportioning: {knee_bar: 40.0, slope: 0.4}
  front: {radius_m: 0.30, inertia_kgm2: 0.714, viscous_nms: 0.05, brake_gain_nm_per_bar: 12.0, cornering_stiffness_n_per_rad: 60000.0, surface: wet_concrete}
  rear: {radius_m: 0.30, inertia_kgm2: 0.714, viscous_nms: 0.05, brake_gain_nm_per_bar: 8.0, cornering_stiffness_n_per_rad: 55000.0, surface: wet_concrete}
