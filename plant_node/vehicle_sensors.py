"""The car's sensors: four toothed-wheel speed sensors and the longitudinal
accelerometer (the test cell's models and faults, ``sensors.py``), the pressure
sensors (master cylinder and four calipers); no drum (VEHICLE_MOTION's DrumQual
FAULT, DrumSpeed 0). Read when the frame that carries them is due; the noise comes
from the car's seeded generator in the order the frames go out. A fault's ``wheel``
names one wheel (front_left ...), an axle (front, rear) or a side (left, right)."""

from __future__ import annotations

import math

from . import vehicle_core as vc
from .sensors import G, _WheelSensor
from .vehicle import SUFFIX, WHEELS4, VehicleCell, names_wheel


class VehicleSensors:
    """The readings of one car's sensors, named as abs_vehicle.dbc's signals."""

    def __init__(self, cell: VehicleCell) -> None:
        self.cell = cell
        pitch = 2.0 * math.pi / cell.edges_per_rev
        self.wheels = [_WheelSensor(pitch_nominal=pitch, omega=float(cell.S[vc.W + i])) for i in range(4)]
        self.accel_frozen: float | None = None

    def _hit(self, kind: str, wheel: str) -> list:
        return [f for f in self.cell.faults(kind) if names_wheel(f.wheel, wheel)]

    def _wheel_speed(self, i: int) -> tuple[float, int]:
        """As the test cell's (``Sensors._wheel_speed``), for wheel ``i`` of the car."""
        c = self.cell
        cfg = c.plant.sensors.wheel_speed
        sen = self.wheels[i]
        t = c.cycle_time
        n = int(c.S[vc.N_EDGES + i])
        c.S[vc.N_EDGES + i] = 0.0
        wheel = WHEELS4[i]
        dead = bool(self._hit("wheel_dropout", wheel))
        if dead:
            n = 0
        if cfg.model != "toothed":
            sen.omega = 0.0 if dead else float(c.S[vc.W + i])
            if cfg.model == "noisy" and cfg.noise_rad_s_rms > 0 and not dead:
                sen.omega += c.gauss() * cfg.noise_rad_s_rms
        elif n > 0:
            t_last = float(c.S[vc.T_EDGE + i])
            if cfg.jitter_us > 0:
                t_last += c.gauss() * cfg.jitter_us * 1e-6
            dt_edges = t_last - sen.t_ref
            if dt_edges > 1e-6:
                sen.omega = n * sen.pitch_nominal / dt_edges
            sen.t_ref = t_last
        else:
            since = t - sen.t_ref
            if since > 0.1:
                sen.omega = 0.0
            elif since > 0:
                sen.omega = min(sen.omega, sen.pitch_nominal / since)
        omega = sen.omega
        if self._hit("wheel_stuck", wheel):
            if sen.frozen is None:
                sen.frozen = omega
            omega = sen.frozen
        else:
            sen.frozen = None
        for f in self._hit("wheel_spike", wheel):
            omega += f.value
        qual = 1 if self._hit("wheel_quality", wheel) else 0
        return max(0.0, omega), qual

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
        ac = c.plant.sensors.accel
        n = c.S[vc.ACC_N]
        a_mean = float(c.S[vc.ACC_SUM] / n) if n > 0 else float(c.S[vc.ACC_F])
        c.S[vc.ACC_SUM] = 0.0
        c.S[vc.ACC_N] = 0.0
        a = a_mean / G + ac.bias_g
        for f in c.faults("accel_bias_jump"):
            a += f.value
        if ac.noise_g_rms > 0:
            a += c.gauss() * ac.noise_g_rms
        if ac.resolution_g > 0:
            a = round(a / ac.resolution_g) * ac.resolution_g
        a = max(-ac.range_g, min(ac.range_g, a))
        if c.faults("accel_stuck"):
            if self.accel_frozen is None:
                self.accel_frozen = a
            a = self.accel_frozen
        else:
            self.accel_frozen = None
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
