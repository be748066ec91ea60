# The controller on a car's bus (abs-node replay ... --map configs/maps/rav4_2019.yaml --config configs/maps/vehicle_abs.yaml):
# the vehicle profile's defaults (abs_node/config.py VEHICLE_PROFILE, docs/replay-maps.md); any key may be set below it.
profile: vehicle
