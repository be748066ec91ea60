description: >-
  Commissioning run for abs-node identify: the wheels lifted off the drum (release, a 5 bar
  step and hold: the free wheel's inertia and the command-to-pressure delay; a full-apply
  and a full-release ramp: the actuator's torque rate over the pressure range), then back
  on the drum (a slow apply through the friction peak: the tyre's peak slip), the
  dynamometer holding the drum's speed all along. The valves follow the commissioning
  law's sequence (controller.law: commission).
duration_s: 21.0
end: duration
initial_speed_mps: 17.88
pedal: {apply_at_s: 0.5, ramp_s: 0.02}
lift:
  - {wheel: both, at_s: 0.3, until_s: 9.0}
surfaces: {front: dry_drum, rear: dry_drum}
plant:
  drum: {spin_up_s: 21.0}     # the dynamometer holds the drum at speed for the whole run
controller:
  controller: {law: commission}
  estimator: {source: drum}
