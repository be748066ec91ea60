# The controller on the sedan bus of sedan.dbc: 10 ms wheel-speed frames, no caliper sensors.
period_ms: 10.0
estimator:
  pressure_source: master
