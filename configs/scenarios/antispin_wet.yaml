description: "Antispin on the wet drum: 400 N m drive torque on the front wheel from 0.5 s, pump pressure for the valves"
period_ms: 5.0
duration_s: 4.0
end: duration
initial_speed_mps: 3.0
pedal: {apply_at_s: 100.0}
surfaces: {front: wet_drum, rear: wet_drum}
drive:
  - {wheel: front, torque_nm: 400.0, at_s: 0.5, ramp_s: 0.1}
plant:
  hydraulics: {pump_bar: 100.0}
controller:
  controller: {supply_bar: 100.0}
