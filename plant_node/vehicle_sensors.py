"""The car's sensors: four toothed-wheel speed sensors and the longitudinal
accelerometer (the test cell's models and faults, ``sensors.py``), the pressure
sensors (master cylinder and four calipers); no drum (VEHICLE_MOTION's DrumQual
FAULT, DrumSpeed 0). Read when the frame that carries them is due; the noise comes
from the car's seeded generator in the order the frames go out. A fault's ``wheel``
names one wheel (front_left ...), an axle (front, rear) or a side (left, right)."""

from __future__ import annotations

from . import vehicle_core as vc
from .sensors import Sensors
from .vehicle import SUFFIX, WHEELS4, names_wheel


class VehicleSensors(Sensors):
    """The readings of one car's sensors, named as abs_vehicle.dbc's signals (the wheel
    speeds and the accelerometer as the test cell's, ``Sensors``, on the car's state)."""

    K = vc
    WHEELS = WHEELS4

    def _hit(self, kind: str, wheel: str) -> list:
        return [f for f in self.cell.faults(kind) if names_wheel(f.wheel, wheel)]

    def wheel_speeds(self) -> dict[str, float]:
        out: dict[str, float] = {}
        readings = [self._wheel_speed(i) for i in range(4)]
        for s, (_, q) in zip(SUFFIX, readings):
            out[f"WheelQual_{s}"] = q
        for s, (w, _) in zip(SUFFIX, readings):
            out[f"WheelSpeed_{s}"] = w
        return out

    def vehicle_motion(self) -> dict[str, float]:
        c = self.cell
        a = self._accel_x()
        return {
            "AccelQual": 1 if c.faults("accel_quality") else 0,
            "DrumQual": 1,  # a car has no drum: FAULT
            "AccelX": a,
            "DrumSpeed": 0.0,
        }

    def brake_status(self) -> dict[str, float]:
        c = self.cell
        sd = c.plant.sensors.pressure_noise_bar_rms
        noise = [c.gauss() * sd for _ in range(5)] if sd > 0 else [0.0] * 5
        out: dict[str, float] = {
            "PedalSwitch": 1 if c.pedal_applied() else 0,
            "MasterCylPressure": max(0.0, float(c.S[vc.PMC]) + noise[0]),
        }
        for i, s in enumerate(SUFFIX):
            out[f"CaliperPressure_{s}"] = max(0.0, float(c.S[vc.P + i]) + noise[1 + i])
        return out
