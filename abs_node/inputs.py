"""The controller's inputs of one cycle as typed measurements, read from the parser.

``Inputs.read`` turns the last good values of the sensor messages into a
``Measurements`` (speeds, acceleration, pressures, pedal), says whether the trigger frame
is new since the last cycle and how long the sample covers (``dt``: the time between the
trigger frames' arrivals, so a jittering bus or a lost frame is integrated over its real
time); ``Inputs.edges`` says which wheel's reading is a new one (a toothed-wheel sensor
holds its value until the next edge, so a bit-identical reading where less than about
1.5 edges per period are expected is a repeat; a reading of 0, a wheel at rest, never is).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from abs_common.wire import Parser

from .config import AbsConfig

G = 9.80665


@dataclass(slots=True)
class Measurements:
    fresh: bool  # a new trigger frame came since the last cycle
    complete: bool  # every sensor message has been received (the fields below are valid)
    dt: float = 0.0  # s since the previous trigger frame (its arrival: receive time, simulation time, log time)
    omega: tuple[float, ...] = (0.0, 0.0)  # wheel angular speeds per channel (the DBC's order), rad/s
    rim: tuple[float, ...] = (0.0, 0.0)  # rim speeds omega * r, m/s
    accel_mps2: float = 0.0  # longitudinal acceleration, m/s^2 (braking negative)
    drum_mps: float = 0.0  # the test cell's drum reference speed, m/s
    pedal: bool = False
    pressure_bar: tuple[float, ...] = (0.0, 0.0)  # brake pressure per wheel (caliper or master)
    master_bar: float = 0.0

    def select(self, into: int, source: int) -> "Measurements":
        """These measurements with channel ``into`` reading what channel ``source`` reads
        (select-low: the axle's controller sees its lower wheel)."""
        if into == source:
            return self

        def put(t: tuple) -> tuple:
            return tuple(t[source] if i == into else x for i, x in enumerate(t))

        return Measurements(self.fresh, self.complete, self.dt, put(self.omega), put(self.rim), self.accel_mps2, self.drum_mps,
                            self.pedal, put(self.pressure_bar), self.master_bar)


class Inputs:
    def __init__(self, cfg: AbsConfig, channels: tuple | None = None) -> None:
        """``channels``: the contract's (``Contract.channels``; default the test cell's front and rear)."""
        from abs_common.channels import channels_of

        self.trigger = cfg.trigger
        self.ch = channels or channels_of(["WheelSpeed_F", "WheelSpeed_R"])
        self.n = len(self.ch)
        self.radii = tuple(cfg.axle(c.axle).radius_m for c in self.ch)
        self.speed_sigs = tuple(c.sig("WheelSpeed") for c in self.ch)
        self.caliper_sigs = tuple(c.sig("CaliperPressure") for c in self.ch)
        self.zero = (0.0,) * self.n  # a channel's value before its message came
        self.caliper = cfg.estimator.pressure_source == "caliper"
        c = cfg.controller
        self.edges_per_rev = c.wheel_edges_per_rev
        self.hold_stale = c.hold_stale
        self.dt = cfg.dt
        self.dt_min, self.dt_max = 0.25 * cfg.dt, 4.0 * cfg.dt
        self.last_trigger_ns: int | None = None
        self.last_updates = 0
        self.omega_seen = [-1.0] * self.n  # last wheel-speed values taken

    def read(self, parser: Parser) -> Measurements:
        trig = parser.state(self.trigger)
        fresh = trig.updates != self.last_updates
        self.last_updates = trig.updates
        dt = self.dt
        if fresh:
            t = trig.last_ok_ns
            if self.last_trigger_ns is not None and t is not None and t > self.last_trigger_ns:
                # the time the sample covers: from the previous trigger frame's arrival to this
                # one's, within a quarter and four periods (a frame lost: two periods); frames
                # with one timestamp (the start of a lock-step run, a coarse log) take the period
                dt = min(max((t - self.last_trigger_ns) / 1e9, self.dt_min), self.dt_max)
            self.last_trigger_ns = t
        ws, vm, bs = parser.values("WHEEL_SPEEDS"), parser.values("VEHICLE_MOTION"), parser.values("BRAKE_STATUS")
        zero = self.zero
        if not bs:
            return Measurements(fresh, False, dt, zero, zero, pressure_bar=zero)
        pressure = tuple(bs[s] for s in self.caliper_sigs) if self.caliper else (bs["MasterCylPressure"],) * self.n
        if not (ws and vm):
            return Measurements(fresh, False, dt, zero, zero, pressure_bar=pressure)
        om = tuple(ws[s] for s in self.speed_sigs)
        r = self.radii
        # (positional: the field order of Measurements; this runs every cycle)
        return Measurements(fresh, True, dt, om, tuple(w * ri for w, ri in zip(om, r)), vm["AccelX"] * G, vm["DrumSpeed"],
                            bool(bs["PedalSwitch"]), pressure, bs["MasterCylPressure"])

    def edges(self, m: Measurements) -> tuple[bool, ...]:
        """Per wheel: is this reading a new one? Only on a fresh cycle, which also makes
        it the reading the next is compared with."""
        if not m.fresh:
            return (False,) * self.n
        out = []
        for i in range(self.n):
            w = m.omega[i]
            out.append(
                w != self.omega_seen[i]
                or w == 0.0  # a wheel at rest (locked): its reading is news, never a held value
                or self.edges_per_rev * w * self.dt > 1.5 * math.tau
                or not self.hold_stale
            )
            self.omega_seen[i] = w
        return tuple(out)
