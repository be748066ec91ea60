"""The test cell's sensors: toothed-wheel speed sensors, the accelerometer, the
pressure sensors and the drum reference, with their faults. Each is read when the
frame that carries it is due (its reading covers the time since the last one) and
draws its noise from the cell's seeded generator, in the order the frames go out."""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import core
from .cell import WHEELS, TestCell

G = 9.80665


@dataclass
class _WheelSensor:
    pitch_nominal: float  # rad between edges
    t_ref: float = 0.0  # time of the last edge used
    omega: float = 0.0  # last reading, rad/s
    frozen: float | None = None  # the held reading of a stuck sensor


class Sensors:
    """The readings of one test cell's sensors, named as the DBC's signals.

    The wheel-speed sensors and the accelerometer serve the car too (``VehicleSensors``):
    ``K`` is the physics core whose state indices they read, ``WHEELS`` the wheels'
    names, ``_hit`` which faults name a wheel."""

    K = core
    WHEELS: tuple[str, ...] = WHEELS

    def __init__(self, cell: TestCell) -> None:
        self.cell = cell
        pitch = 2.0 * math.pi / cell.edges_per_rev
        self.wheels = [_WheelSensor(pitch_nominal=pitch, omega=float(cell.S[self.K.W + i])) for i in range(len(self.WHEELS))]
        self.accel_frozen: float | None = None

    def _hit(self, kind: str, wheel: str) -> list:
        """The active faults of ``kind`` on ``wheel``."""
        return [f for f in self.cell.faults(kind) if f.wheel == wheel]

    def _wheel_speed(self, i: int) -> tuple[float, int]:
        """Toothed wheel: the speed from the time between the edges seen since the last
        reading (held, then decaying, while none comes); ideal or noisy: the true speed."""
        c = self.cell
        K = self.K
        cfg = c.plant.sensors.wheel_speed
        sen = self.wheels[i]
        t = c.cycle_time
        n = int(c.S[K.N_EDGES + i])
        c.S[K.N_EDGES + i] = 0.0
        wheel = self.WHEELS[i]
        dead = bool(self._hit("wheel_dropout", wheel))
        if dead:
            n = 0
        if cfg.model != "toothed":  # the true speed at the reading (ideal), plus noise (noisy)
            sen.omega = 0.0 if dead else float(c.S[K.W + i])
            if cfg.model == "noisy" and cfg.noise_rad_s_rms > 0 and not dead:
                sen.omega += c.gauss() * cfg.noise_rad_s_rms
        elif n > 0:
            t_last = float(c.S[K.T_EDGE + i])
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

    def _accel_x(self) -> float:
        """The accelerometer's reading, g: its mean since the last reading, bias, faults,
        noise, resolution and range."""
        c = self.cell
        K = self.K
        ac = c.plant.sensors.accel
        # the sensor oversamples and averages over the period (no aliasing of the PWM ripple)
        n = c.S[K.ACC_N]
        a_mean = float(c.S[K.ACC_SUM] / n) if n > 0 else float(c.S[K.ACC_F])
        c.S[K.ACC_SUM] = 0.0
        c.S[K.ACC_N] = 0.0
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
        return a

    def wheel_speeds(self) -> dict[str, float]:
        (wf, qf), (wr, qr) = self._wheel_speed(0), self._wheel_speed(1)
        return {"WheelQual_F": qf, "WheelQual_R": qr, "WheelSpeed_F": wf, "WheelSpeed_R": wr}

    def vehicle_motion(self) -> dict[str, float]:
        c = self.cell
        a = self._accel_x()
        drum = float(c.S[core.V])
        if c.plant.sensors.drum_noise_mps_rms > 0:
            drum += c.gauss() * c.plant.sensors.drum_noise_mps_rms
        return {
            "AccelQual": 1 if c.faults("accel_quality") else 0,
            "DrumQual": 0,
            "AccelX": a,
            "DrumSpeed": max(0.0, drum),
        }

    def brake_status(self) -> dict[str, float]:
        c = self.cell
        sd = c.plant.sensors.pressure_noise_bar_rms
        noise = (c.gauss() * sd, c.gauss() * sd, c.gauss() * sd) if sd > 0 else (0.0, 0.0, 0.0)
        return {
            "PedalSwitch": 1 if c.pedal_applied() else 0,
            "MasterCylPressure": max(0.0, float(c.S[core.PMC]) + noise[0]),
            "CaliperPressure_F": max(0.0, float(c.S[core.P]) + noise[1]),
            "CaliperPressure_R": max(0.0, float(c.S[core.P + 1]) + noise[2]),
        }
