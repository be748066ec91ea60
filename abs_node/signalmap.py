"""Signal maps: another vehicle's bus translated into this project's sensor messages.

A map (YAML, schema in docs/replay-maps.md, ``abs-node replay --map-help``) names the
foreign DBC and, for each of this project's sensor messages, where each of its signals
comes from: one foreign signal, or a function of several (``mean``, ``min``, ``max``,
``select``), with a unit (``km/h``, ``rad/s``, ``g`` ...) converted to this project's,
a linear ``scale``/``offset``, an ``enum`` turned into a flag, or a constant ``value``.

The translation works as a gateway would: the foreign frames are checked (the foreign
bus's own checksum and alive counter, where the map names them), decoded with cantools
(multiplexed signals included) and their latest values kept per message; every arrival of
the trigger message (the foreign wheel speeds) emits one frame of each of this project's
sensor messages, protected as this project's wire wants, as long as every foreign message
it needs is within its timeout. A foreign message's cycle comes from the map, else the
foreign DBC's ``GenMsgCycleTime``, else it is measured from the log (and said so).

Capture gaps: a lossy capture (a logger that dropped frames) shows as gaps in messages of a
known cycle while the log's whole frame rate falls far below its usual one. They are found
before the replay; with ``gaps: bridge`` each foreign message is bridged across its capture
gaps (its values interpolated on a straight line between the frames either side, at its
cycle) so the node runs on as if the frames had been there; with ``gaps: live`` the node
sees the gaps as the live node would (timeouts, DEGRADED, FAULT). A gap during which the
rest of the bus kept its usual rate is a sensor that went silent: never bridged.
"""

from __future__ import annotations

import bisect
import math
from array import array
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

import can

from abs_common import config as cfgmod
from abs_common.config import ConfigError
from abs_common.dbc import Contract
from abs_common.wire import Encoder

G = 9.80665

# ------------------------------------------------------------------ units

SPEED_UNITS = {"km/h": 1 / 3.6, "kph": 1 / 3.6, "m/s": 1.0, "mph": 0.44704}
ROT_UNITS = {"rad/s": 1.0, "rpm": math.tau / 60.0, "deg/s": math.pi / 180.0}
ACCEL_UNITS = {"m/s^2": 1.0, "m/s2": 1.0, "g": G}
PRESSURE_UNITS = {"bar": 1.0, "kPa": 0.01, "MPa": 10.0, "psi": 0.0689476}
UNITS = sorted({*SPEED_UNITS, *ROT_UNITS, *ACCEL_UNITS, *PRESSURE_UNITS})


def converter(unit: str | None, target: str | None, radius_m: float, where: str) -> Callable[[float], float]:
    """Value in ``unit`` -> value in ``target`` (this project's signal's unit); a linear
    speed to a wheel's rad/s takes the axle's rolling radius from the controller config."""
    if unit is None or unit == target or not target:
        return lambda v: v
    if target == "rad/s":
        if unit in SPEED_UNITS:
            k = SPEED_UNITS[unit] / radius_m
            return lambda v: v * k
        if unit in ROT_UNITS:
            k = ROT_UNITS[unit]
            return lambda v: v * k
    if target == "m/s" and unit in SPEED_UNITS:
        k = SPEED_UNITS[unit]
        return lambda v: v * k
    if target == "g" and unit in ACCEL_UNITS:
        k = ACCEL_UNITS[unit] / G
        return lambda v: v * k
    if target == "m/s^2" and unit in ACCEL_UNITS:
        k = ACCEL_UNITS[unit]
        return lambda v: v * k
    if target == "bar" and unit in PRESSURE_UNITS:
        k = PRESSURE_UNITS[unit]
        return lambda v: v * k
    raise ConfigError(f"{where}.unit: cannot convert {unit!r} to {target!r} (units: {', '.join(UNITS)})")


# ------------------------------------------------------------------ the foreign bus's protection


def _toyota(fid: int, data: bytes) -> int:
    """Toyota/Lexus: the sum of the ID's bytes, the length and every byte but the last."""
    return (len(data) + (fid & 0xFF) + ((fid >> 8) & 0xFF) + sum(data[:-1])) & 0xFF


def _xor(fid: int, data: bytes) -> int:
    """The XOR of every byte but the last."""
    x = 0
    for b in data[:-1]:
        x ^= b
    return x


def _crc8(poly: int, init: int, xorout: int) -> Callable[[int, bytes], int]:
    def f(fid: int, data: bytes) -> int:
        crc = init
        for b in data[:-1]:
            crc ^= b
            for _ in range(8):
                crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        return crc ^ xorout

    return f


def _honda(fid: int, data: bytes) -> int:
    """Honda: 4 bits, the nibble sum of the ID and the data (its own nibble left out), negated."""
    s = 0
    i = fid
    while i:
        s += i & 0xF
        i >>= 4
    for k, b in enumerate(data):
        s += b >> 4
        s += 0 if k == len(data) - 1 else b & 0xF
    return (8 - s) & 0xF


# name -> f(frame_id, data) -> the checksum the frame should carry (compared with the
# map's checksum signal). A plug-in: ``register_checksum("mybrand", f)`` before loading.
CHECKSUMS: dict[str, Callable[[int, bytes], int]] = {
    "toyota": _toyota,
    "xor": _xor,
    "sae_j1850": _crc8(0x1D, 0xFF, 0xFF),  # CRC-8 SAE J1850 over the frame's other bytes (its last byte the CRC)
    "crc8_h2f": _crc8(0x2F, 0xFF, 0xFF),  # AUTOSAR's CRC8H2F
    "honda": _honda,
}


def register_checksum(name: str, fn: Callable[[int, bytes], int]) -> None:
    CHECKSUMS[name] = fn


# ------------------------------------------------------------------ the map


@dataclass
class SourceMsg:
    """One foreign message the map reads."""

    name: str
    msg: Any  # cantools message
    cycle_ms: float | None = None
    cycle_from: str = ""  # map | dbc | measured
    timeout_ms: float | None = None
    counter: dict | None = None  # {signal, modulo, max_step}
    checksum: dict | None = None  # {kind, signal}
    bridge: str | None = None  # across a capture gap: line (interpolated) or hold (the last values); default line for the trigger
    times: array = field(default_factory=lambda: array("d"))  # every arrival (the capture's timing)
    ok_t: list[float] = field(default_factory=list)  # arrivals that passed the checks
    ok_v: list[dict] = field(default_factory=list)  # their values (merged: a multiplexed page updates its own)
    rejected: list[tuple[float, str, str]] = field(default_factory=list)  # (t, why, data hex)
    ok_c: list[int] = field(default_factory=list)  # (counter:) their alive counters, checked once the cycle is known
    ok_d: list[str] = field(default_factory=list)


@dataclass
class Expr:
    """One of this project's signals as a function of foreign signals."""

    fn: str  # source mean min max select value
    refs: list[tuple[str, str]]  # (message, signal)
    value: float = 0.0
    scale: float = 1.0
    offset: float = 0.0
    enum: tuple | None = None
    conv: Callable[[float], float] = lambda v: v

    def __call__(self, vals: dict[str, dict]) -> float | None:
        if self.fn == "value":
            return self.value
        xs = []
        for m, s in self.refs:
            v = vals[m].get(s)
            if v is not None:
                xs.append(float(v))
                if self.fn == "select":
                    break
        if not xs:
            return None
        if self.fn in ("source", "select"):
            x = xs[0]
        elif self.fn == "mean":
            x = sum(xs) / len(xs)
        elif self.fn == "min":
            x = min(xs)
        else:
            x = max(xs)
        if self.enum is not None:
            return 1.0 if x in self.enum else 0.0
        return self.conv(x * self.scale + self.offset)


TOP_KEYS = {"dbc", "channel", "period_ms", "gaps", "reference", "sources", "messages", "crc", "counter"}
SIG_FNS = ("source", "mean", "min", "max", "select", "value")
SIG_KEYS = {*SIG_FNS, "scale", "offset", "unit", "enum"}


class ForeignMap:
    """A loaded map: the foreign DBC, its sources, this project's messages as expressions."""

    def __init__(self, path: str | Path, contract: Contract, cfg: Any = None) -> None:
        import cantools

        self.path = Path(path)
        p = str(self.path)
        raw = cfgmod.read_yaml(self.path)
        if not isinstance(raw, dict):
            raise ConfigError(f"{p}: (top level): expected a mapping")
        bad = set(raw) - TOP_KEYS
        if bad:
            raise ConfigError(f"{p}: {sorted(bad)[0]}: unknown key (keys: {', '.join(sorted(TOP_KEYS - {'crc', 'counter'}))})")
        for k in ("crc", "counter"):
            if raw.get(k):
                raise ConfigError(f"{p}: {k}: removed (it checked nothing); give the foreign bus's own protection per message: "
                                  f"sources.<MESSAGE>.checksum / .counter (docs/replay-maps.md)")
        if "dbc" not in raw:
            raise ConfigError(f"{p}: dbc: missing (the foreign DBC, relative to the map file)")
        dbc = (self.path.parent / str(raw["dbc"])).resolve()
        try:
            self.db = cantools.database.load_file(str(dbc), strict=False)
        except FileNotFoundError:
            raise ConfigError(f"{p}: dbc: {dbc} not found") from None
        except Exception as exc:  # noqa: BLE001 - cantools' many parse errors
            raise ConfigError(f"{p}: dbc: cannot load {dbc}: {str(exc).splitlines()[0]}") from None
        self.dbc_name = dbc.name
        self.channel = None if raw.get("channel") is None else str(raw["channel"])
        self.period_ms = raw.get("period_ms")
        if self.period_ms is not None and not (isinstance(self.period_ms, (int, float)) and 1 <= self.period_ms <= 100):
            raise ConfigError(f"{p}: period_ms: expected a number within 1..100")
        self.gaps = raw.get("gaps", "bridge")
        if self.gaps not in ("bridge", "live"):
            raise ConfigError(f"{p}: gaps: expected bridge or live, got {self.gaps!r}")
        self.contract = contract
        self.sources: dict[str, SourceMsg] = {}
        srcs = raw.get("sources") or {}
        if not isinstance(srcs, dict):
            raise ConfigError(f"{p}: sources: expected a mapping of foreign message -> settings")
        msgs = raw.get("messages")
        if not isinstance(msgs, dict) or not msgs:
            raise ConfigError(f"{p}: messages: expected a mapping of this project's message -> its signals")
        needed = set(contract.sensor_messages()) if hasattr(contract, "sensor_messages") else {"WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"}
        needed &= {"WHEEL_SPEEDS", "VEHICLE_MOTION", "BRAKE_STATUS"}
        missing = needed - set(msgs)
        if missing:
            raise ConfigError(f"{p}: messages: {', '.join(sorted(missing))} not mapped")
        radius = {"front": 0.3, "rear": 0.3}
        if cfg is not None:
            radius = {"front": cfg.front.radius_m, "rear": cfg.rear.radius_m}
        self.exprs: dict[str, dict[str, Expr]] = {}
        self.trigger: str | None = None
        for ours, mm in msgs.items():
            where = f"{p}: messages.{ours}"
            try:
                spec = contract.message(ours)
            except Exception:  # noqa: BLE001
                raise ConfigError(f"{where}: not a message of this project's DBC") from None
            if not isinstance(mm, dict) or not isinstance(mm.get("signals"), dict):
                raise ConfigError(f"{where}.signals: expected a mapping of signal -> source")
            default_msg = mm.get("message")
            if default_msg is not None:
                self._source(str(default_msg), srcs, f"{where}.message")
            ex: dict[str, Expr] = {}
            for sig, sd in mm["signals"].items():
                w = f"{where}.signals.{sig}"
                if sig not in spec.signals:
                    hint = ""
                    if sig.startswith("Wheel") or sig.startswith("Caliper"):
                        n = len(contract.channels)
                        hint = (f" (the controller's DBC has {n} channels: "
                                + ("map _F/_R, e.g. an axle's mean, or give the config profile: vehicle for a car's four)" if n == 2
                                   else "map _FL _FR _RL _RR)"))
                    raise ConfigError(f"{w}: not a signal of {ours}{hint}")
                ex[sig] = self._expr(sd, default_msg, srcs, w, spec, sig, radius)
            unmapped = [s for s in spec.payload_signals if s not in ex]
            if unmapped:
                raise ConfigError(f"{where}.signals: {', '.join(unmapped)} not mapped (use value: ...)")
            self.exprs[ours] = ex
            if ours == "WHEEL_SPEEDS":
                trig = mm.get("trigger") or default_msg or next((m for e in ex.values() for m, _ in e.refs), None)
                if trig is None:
                    raise ConfigError(f"{where}: no foreign message to trigger the cycle (give trigger: MESSAGE)")
                self._source(str(trig), srcs, f"{where}.trigger")
                self.trigger = str(trig)
        self.reference: Expr | None = None
        if raw.get("reference") is not None:
            self.reference = self._expr(raw["reference"], None, srcs, f"{p}: reference", None, "", radius, target="m/s")
        for name, sd in srcs.items():
            if name not in self.sources:
                self._source(str(name), srcs, f"{p}: sources.{name}")
        self.encoder = Encoder(contract, list(self.exprs))
        self.by_id = {s.msg.frame_id: s for s in self.sources.values()}
        self.routes = self.by_id  # (the ids the map reads)

    # -- loading helpers
    def _source(self, name: str, srcs: dict, where: str) -> SourceMsg:
        if name in self.sources:
            return self.sources[name]
        try:
            m = self.db.get_message_by_name(name)
        except KeyError:
            raise ConfigError(f"{where}: no {name!r} in {self.dbc_name}") from None
        s = SourceMsg(name=name, msg=m)
        opts = srcs.get(name) or {}
        w = f"{self.path}: sources.{name}"
        if not isinstance(opts, dict):
            raise ConfigError(f"{w}: expected a mapping (cycle_ms, timeout_ms, counter, checksum)")
        bad = set(opts) - {"cycle_ms", "timeout_ms", "counter", "checksum", "bridge"}
        if bad:
            raise ConfigError(f"{w}.{sorted(bad)[0]}: unknown key (cycle_ms, timeout_ms, counter, checksum, bridge)")
        if opts.get("bridge") not in (None, "line", "hold"):
            raise ConfigError(f"{w}.bridge: expected line or hold")
        s.bridge = opts.get("bridge")
        for k in ("cycle_ms", "timeout_ms"):
            v = opts.get(k)
            if v is not None and not (isinstance(v, (int, float)) and v > 0):
                raise ConfigError(f"{w}.{k}: expected a time > 0 ms")
        if opts.get("cycle_ms"):
            s.cycle_ms, s.cycle_from = float(opts["cycle_ms"]), "map"
        elif m.cycle_time:
            s.cycle_ms, s.cycle_from = float(m.cycle_time), "dbc"
        s.timeout_ms = opts.get("timeout_ms")
        names = {x.name for x in m.signals}
        if opts.get("counter") is not None:
            c = opts["counter"]
            c = {"signal": c} if isinstance(c, str) else c
            if not isinstance(c, dict) or c.get("signal") not in names:
                raise ConfigError(f"{w}.counter.signal: expected a signal of {name} (counter: {{signal: NAME, modulo: 16, max_step: 1}})")
            sig = m.get_signal_by_name(c["signal"])
            s.counter = {"signal": c["signal"], "modulo": int(c.get("modulo", 1 << sig.length)), "max_step": int(c.get("max_step", 1))}
        if opts.get("checksum") is not None:
            c = opts["checksum"]
            if not isinstance(c, dict) or c.get("kind") not in CHECKSUMS or c.get("signal") not in names:
                raise ConfigError(f"{w}.checksum: expected {{kind: {'|'.join(CHECKSUMS)}, signal: a signal of {name}}}")
            s.checksum = dict(c)
        self.sources[name] = s
        return s

    def _expr(self, sd: Any, default_msg: str | None, srcs: dict, w: str, spec: Any, sig: str,
              radius: dict, target: str | None = None) -> Expr:
        if not isinstance(sd, dict):
            sd = {"source": sd} if isinstance(sd, str) else {"value": sd}
        bad = set(sd) - SIG_KEYS
        if bad:
            raise ConfigError(f"{w}.{sorted(bad)[0]}: unknown key (keys: {', '.join(sorted(SIG_KEYS))})")
        fns = [f for f in SIG_FNS if f in sd]
        if len(fns) != 1:
            raise ConfigError(f"{w}: give exactly one of {', '.join(SIG_FNS)}")
        fn = fns[0]
        if fn == "value":
            try:
                return Expr("value", [], value=float(sd["value"]))
            except (TypeError, ValueError):
                raise ConfigError(f"{w}.value: expected a number") from None
        arg = sd[fn]
        items = arg if isinstance(arg, list) else [arg]
        if fn in ("mean", "min", "max", "select") and not isinstance(arg, list):
            raise ConfigError(f"{w}.{fn}: expected a list of MESSAGE.SIGNAL")
        refs = []
        for it in items:
            it = str(it)
            mname, dot, sname = it.rpartition(".")
            if not dot:
                if default_msg is None:
                    raise ConfigError(f"{w}.{fn}: {it!r}: write MESSAGE.SIGNAL (or give the message: key)")
                mname, sname = default_msg, it
            src = self._source(mname, srcs, f"{w}.{fn}")
            if sname not in {x.name for x in src.msg.signals}:
                raise ConfigError(f"{w}.{fn}: no {sname!r} in {mname}")
            refs.append((mname, sname))
        e = Expr(fn, refs)
        try:
            e.scale = float(sd.get("scale", 1.0))
            e.offset = float(sd.get("offset", 0.0))
        except (TypeError, ValueError):
            raise ConfigError(f"{w}: scale and offset must be numbers") from None
        if sd.get("enum") is not None:
            vals = sd["enum"] if isinstance(sd["enum"], list) else [sd["enum"]]
            out = []
            for v in vals:
                if isinstance(v, str):  # a value-table name of the foreign signal
                    fsig = self.sources[refs[0][0]].msg.get_signal_by_name(refs[0][1])
                    codes = {str(n): k for k, n in (fsig.choices or {}).items()}
                    if v not in codes:
                        raise ConfigError(f"{w}.enum: {v!r} is no value of {refs[0][1]} ({', '.join(codes) or 'it has no value table'})")
                    out.append(float(codes[v]))
                else:
                    out.append(float(v))
            e.enum = tuple(out)
        if target is None and spec is not None:
            target = spec.cantools_message.get_signal_by_name(sig).unit
        axle = "rear" if sig.endswith(("_R", "_RL", "_RR")) else "front"
        unit = sd.get("unit")
        if unit is not None and unit not in UNITS:
            raise ConfigError(f"{w}.unit: {unit!r} unknown (units: {', '.join(UNITS)})")
        if unit is None and target == "m/s":  # the reference: the foreign signal's own unit if the DBC says
            fsig = self.sources[refs[0][0]].msg.get_signal_by_name(refs[0][1])
            unit = fsig.unit if fsig.unit in UNITS else None
        e.conv = converter(unit, target, radius[axle], w)
        return e

    # -- the log
    def _take(self, tr: Trace, cache: dict[str, dict], m: can.Message, channel: str | None) -> tuple[SourceMsg, dict, dict] | None:
        """One frame, offline or live: counted, filtered by channel, decoded and checked with
        the foreign bus's checksum; the source, the frame's values and the source's merged
        values (a multiplexed page updates its own) if it passed, else None."""
        tr.frames += 1
        if tr.t0 is None:
            tr.t0 = m.timestamp
        tr.t_last = m.timestamp
        if m.is_error_frame or m.is_remote_frame:
            tr.other += 1
            return None
        if channel is not None and str(m.channel) != channel:
            tr.other_channel += 1
            return None
        tr.times.append(m.timestamp)
        tr.by_id.setdefault(m.arbitration_id, array("d")).append(m.timestamp)
        s = self.by_id.get(m.arbitration_id)
        if s is None or m.is_extended_id:
            tr.untranslated += 1
            return None
        t = m.timestamp
        data = bytes(m.data)
        s.times.append(t)
        try:
            vals = s.msg.decode(data, decode_choices=False, allow_truncated=False)
        except Exception as exc:  # noqa: BLE001 - a damaged foreign frame
            s.rejected.append((t, f"cannot decode: {str(exc).splitlines()[0][:60]}", data.hex()))
            return None
        if s.checksum is not None:
            want = CHECKSUMS[s.checksum["kind"]](m.arbitration_id, data)
            if int(vals[s.checksum["signal"]]) != want:
                s.rejected.append((t, f"checksum {s.checksum['kind']}: {int(vals[s.checksum['signal']])} instead of {want}", data.hex()))
                return None
        merged = cache[s.name]
        merged.update(vals)
        return s, vals, merged

    def read(self, messages: Iterable[can.Message]) -> Trace:
        """First pass: every frame checked, decoded and kept per source message."""
        tr = Trace()
        cache: dict[str, dict] = {n: {} for n in self.sources}
        for m in messages:
            got = self._take(tr, cache, m, self.channel)
            if got is None:
                continue
            s, vals, merged = got
            if s.counter is not None:
                s.ok_c.append(int(vals[s.counter["signal"]]))
                s.ok_d.append(bytes(m.data).hex())
            s.ok_t.append(m.timestamp)
            s.ok_v.append(dict(merged))
        return tr

    @staticmethod
    def _timing(s: SourceMsg, measured_s: float | None) -> None:
        """A source's cycle (the map's, the DBC's, else ``measured_s``) and its timeout (the
        map's, else 5 cycles, at least cycle + 20 ms)."""
        if s.cycle_ms is None and measured_s:
            s.cycle_ms, s.cycle_from = round(measured_s * 1e3, 1), "measured"
        if s.timeout_ms is None and s.cycle_ms is not None:
            s.timeout_ms = max(5.0 * s.cycle_ms, s.cycle_ms + 20.0)

    def plan(self, tr: Trace) -> None:
        """Cycles (measured where neither map nor DBC says), timeouts, gaps."""
        import numpy as np

        for s in self.sources.values():
            self._timing(s, _cycle_s(np.frombuffer(s.times, dtype=float) if len(s.times) else np.zeros(0)))
            if s.counter is not None and s.ok_t:
                self._check_counter(s)
        self.find_gaps(tr)

    def find_gaps(self, tr: Trace) -> None:
        """The log's and the bus's usual frame rates, every source's intervals longer than
        its timeout (capture or silent gaps), the capture gaps of the node's sources."""
        import numpy as np

        times = np.frombuffer(tr.times, dtype=float) if len(tr.times) else np.zeros(0)
        dur = (times[-1] - times[0]) if len(times) > 1 else 0.0
        tr.log_rate = len(times) / dur if dur > 0 else 0.0
        # the bus's usual frame rate: every ID at its own cycle (what a lossless capture holds)
        tr.usual_rate = sum(1.0 / c for c in (_cycle_s(np.frombuffer(v, dtype=float)) for v in tr.by_id.values()) if c)
        tr.gaps = []
        for s in self.sources.values():
            if s.timeout_ms is None:
                continue
            t = np.frombuffer(s.times, dtype=float) if len(s.times) else np.zeros(0)
            lim = s.timeout_ms / 1e3
            td = np.diff(t)
            for i in np.nonzero(td > lim)[0]:
                a, b = float(t[i]), float(t[i + 1])
                n = int(np.searchsorted(times, b, "left") - np.searchsorted(times, a, "right"))
                rate = n / (b - a)
                kind = "capture" if rate < 0.5 * tr.usual_rate else "silent"
                tr.gaps.append(Gap(s.name, a, b, kind, round(rate)))
        tr.gaps.sort(key=lambda g: g.a)
        # capture gaps of the node's sources as merged intervals (what the report leaves out)
        node_src = {m for ex in self.exprs.values() for e in ex.values() for m, _ in e.refs}
        iv: list[list[float]] = []
        for g in tr.gaps:
            if g.kind != "capture" or g.message not in node_src:
                continue
            if iv and g.a <= iv[-1][1]:
                iv[-1][1] = max(iv[-1][1], g.b)
            else:
                iv.append([g.a, g.b])
        tr.capture = [(a, b) for a, b in iv]

    @staticmethod
    def _counter_bad(s: SourceMsg, t0: float, c0: int, t: float, c: int) -> str | None:
        """The alive counter must step by 1..max_step from frame to frame; after an interval of
        more than 1.5 cycles frames were lost (on the bus or in the capture) and the counter
        may step by any amount: it resynchronises. Why the frame fails, else None."""
        step = (c - c0) % s.counter["modulo"]
        cyc = (s.cycle_ms or 0.0) / 1e3
        lost = cyc > 0 and t - t0 > 1.5 * cyc
        if not lost and (step == 0 or step > s.counter["max_step"]):
            return f"counter {c0} -> {c}"
        return None

    def _check_counter(self, s: SourceMsg) -> None:
        """Every checksum-passing frame's alive counter against the one before it (_counter_bad)."""
        keep_t, keep_v = [s.ok_t[0]], [s.ok_v[0]]
        for k in range(1, len(s.ok_t)):
            why = self._counter_bad(s, s.ok_t[k - 1], s.ok_c[k - 1], s.ok_t[k], s.ok_c[k])
            if why is not None:
                s.rejected.append((s.ok_t[k], why, s.ok_d[k]))
                continue
            keep_t.append(s.ok_t[k])
            keep_v.append(s.ok_v[k])
        s.rejected.sort(key=lambda x: x[0])
        s.ok_t, s.ok_v = keep_t, keep_v

    @staticmethod
    def _values_at(s: SourceMsg, i: int, t: float) -> dict | None:
        """The values of ``s``'s good frame ``i`` at time ``t``: None once older than its timeout."""
        if i < 0 or t - s.ok_t[i] > (s.timeout_ms or 1e9) / 1e3 + 1e-9:
            return None
        return s.ok_v[i]

    def frames(self, tr: Trace, bridge: bool) -> list[can.Message]:
        """This project's sensor frames, one set per trigger (and, bridged, per cycle of a
        trigger's capture gap), each message only while its foreign sources are fresh."""
        trig = self.sources[self.trigger]
        if not trig.ok_t:
            return []
        cyc = (trig.cycle_ms or 10.0) / 1e3
        cap = {s: [(g.a, g.b) for g in tr.gaps if g.message == s and g.kind == "capture"] for s in self.sources}
        ts = list(trig.ok_t)
        if bridge:
            extra = []
            for a, b in cap[self.trigger]:
                n = int((b - a) / cyc)
                extra.extend(a + k * (b - a) / n for k in range(1, n)) if n > 1 else None
            ts = sorted(ts + extra)
            tr.bridged_cycles = len(extra)
        # per source: the indices i of its good frames a capture gap follows (bridged to i + 1)
        gap_after: dict[str, set[int]] = {}
        for name, s in self.sources.items():
            idx = set()
            if bridge:
                for a, b in cap[name]:
                    i = bisect.bisect_right(s.ok_t, a + 1e-9) - 1
                    if 0 <= i < len(s.ok_t) - 1 and s.ok_t[i + 1] <= b + 1e-9:
                        idx.add(i)
            gap_after[name] = idx
        emit = _Emitter(self, tr)
        for t in ts:
            vals: dict[str, dict | None] = {}
            ident: dict[str, tuple] = {}  # which frame (or bridged frame) each source's values are
            bridged = set()
            for name, s in self.sources.items():
                i = bisect.bisect_right(s.ok_t, t) - 1
                if i >= 0 and i in gap_after[name] and t > s.ok_t[i]:  # inside a capture gap: its straight line,
                    # as frames at the source's own cycle
                    t1, v0, v1 = s.ok_t[i + 1], s.ok_v[i], s.ok_v[i + 1]
                    c = (s.cycle_ms or 10.0) / 1e3
                    k = int((t - s.ok_t[i]) / c)
                    ident[name] = (i, k)
                    f = min(1.0, k * c / (t1 - s.ok_t[i])) if (s.bridge or ("line" if name == self.trigger else "hold")) == "line" else 0.0
                    vals[name] = {k: (v + f * (v1.get(k, v) - v)) if isinstance(v, (int, float)) else v for k, v in v0.items()}
                    bridged.add(name)
                else:
                    vals[name] = self._values_at(s, i, t)
                    if vals[name] is not None:
                        ident[name] = (i, 0)
            emit(t, vals, ident, bridged)
        return emit.out

    def live(self, cycles: dict[str, float | None] | None = None, channel: str | None = None) -> LiveMap:
        """The streaming translator of a live bus (shadow mode): ``feed(msg)`` applies the
        rules of ``read``/``plan``/``frames(bridge=False)`` frame by frame. ``cycles``: the
        cycles (s) measured where neither the map nor the DBC gives one; ``channel``: only
        frames of this channel (None: every frame of the bus listened to)."""
        return LiveMap(self, cycles or {}, channel)

    def reset(self) -> None:
        """Forget every frame read (the map's settings stay)."""
        for s in self.sources.values():
            s.times, s.ok_t, s.ok_v, s.rejected, s.ok_c, s.ok_d = array("d"), [], [], [], [], []

    def measured_cycles(self, messages: Iterable[can.Message]) -> dict[str, float | None]:
        """Each source's cycle (s) measured from ``messages`` by the rule of ``plan`` (None
        where it cannot be: fewer than ten intervals); the frames are forgotten after."""
        import numpy as np

        self.reset()
        self.read(messages)
        out = {n: _cycle_s(np.frombuffer(s.times, dtype=float) if len(s.times) else np.zeros(0)) for n, s in self.sources.items()}
        self.reset()
        return out

    def summary(self) -> dict[str, Any]:
        return {
            n: {
                "id": f"0x{s.msg.frame_id:X}",
                "frames": len(s.times),
                "cycle_ms": s.cycle_ms,
                "cycle_from": s.cycle_from or None,
                "timeout_ms": s.timeout_ms,
                "rejected": len(s.rejected),
                "checks": [x for x in (s.checksum and f"checksum {s.checksum['kind']}", s.counter and "counter") if x],
            }
            for n, s in self.sources.items()
        }


class _Emitter:
    """The rule that makes this project's frames at one trigger time, offline (``frames``) and
    live (``LiveMap``): every message whose foreign sources are fresh; nothing before the
    node's first frames can all be made at once ("started"); a message with sources only
    once per new source frame; every frame stamped with the trigger's time."""

    def __init__(self, fm: ForeignMap, tr: Trace) -> None:
        self.fm, self.tr = fm, tr
        self.order = [n for n in fm.exprs if n != "WHEEL_SPEEDS"] + ["WHEEL_SPEEDS"]
        self.need = {ours: {m for e in ex.values() for m, _ in e.refs} for ours, ex in fm.exprs.items()}
        self.last_id: dict[str, tuple] = {}
        self.started = False
        self.out: list[can.Message] = []
        tr.ref_t, tr.ref_v = [], []

    def __call__(self, t: float, vals: dict[str, dict | None], ident: dict[str, tuple], bridged: set[str]) -> list[can.Message]:
        fm, tr, need = self.fm, self.tr, self.need
        if fm.reference is not None and all(vals.get(m) is not None and m not in bridged for m, _ in fm.reference.refs):
            r = fm.reference(vals)  # type: ignore[arg-type]
            if r is not None:
                tr.ref_t.append(t)
                tr.ref_v.append(r)
        made: dict[str, dict | None] = {}
        for ours in self.order:
            if any(vals.get(m) is None for m in need[ours]):
                made[ours] = None
                continue
            sig: dict | None = {}
            for k, e in fm.exprs[ours].items():
                v = e(vals)  # type: ignore[arg-type]
                if v is None:  # a signal not seen yet (a multiplexed page)
                    sig = None
                    break
                sig[k] = v
            made[ours] = sig
        if not self.started:  # the node's first frames: all of its messages at once (a four-channel
            # node stepping before its first BRAKE_STATUS fails: abs_node.inputs)
            if any(x is None for x in made.values()):
                return []
            self.started = True
        new: list[can.Message] = []
        for ours in self.order:
            sig = made[ours]
            if sig is None:
                tr.stale[ours] = tr.stale.get(ours, 0) + 1
                continue
            if ours != "WHEEL_SPEEDS" and need[ours]:  # a message with sources: once per new source frame
                key = tuple(ident[m] for m in sorted(need[ours]))
                if self.last_id.get(ours) == key:
                    continue
                self.last_id[ours] = key
            new.append(fm.encoder.encode(ours, sig, timestamp=t))
        self.out.extend(new)
        return new


class LiveMap:
    """A map on a live bus (shadow mode): ``feed(msg)`` takes one received frame and returns
    this project's frames it makes (at a trigger frame, stamped with its time), by the rules of
    the offline translation (``ForeignMap.read``, ``plan``, ``frames(bridge=False)``): the
    channel filter, decoding, checksum, alive counter (it resynchronises after 1.5 cycles
    without a frame), freshness by each source's timeout. No capture gaps are bridged: the
    node reacts as live. The frames are received in time order (each timestamp later than the
    one before: the shadow makes them so), as the offline reading assumes of a log."""

    def __init__(self, fm: ForeignMap, cycles: dict[str, float | None], channel: str | None) -> None:
        self.fm, self.channel = fm, channel
        fm.reset()
        for s in fm.sources.values():
            fm._timing(s, cycles.get(s.name))
        self.trace = Trace()
        self.cache: dict[str, dict] = {n: {} for n in fm.sources}
        self.last_c: dict[str, tuple[float, int]] = {}  # per source: (time, counter) of its last checksum-passing frame
        self.emit = _Emitter(fm, self.trace)

    @property
    def frames(self) -> list[can.Message]:
        """Every frame made so far (the node's input)."""
        return self.emit.out

    def feed(self, m: can.Message) -> list[can.Message]:
        fm = self.fm
        got = fm._take(self.trace, self.cache, m, self.channel)
        if got is None:
            return []
        s, vals, merged = got
        t = m.timestamp
        if s.counter is not None:
            c = int(vals[s.counter["signal"]])
            prev = self.last_c.get(s.name)
            self.last_c[s.name] = (t, c)
            why = None if prev is None else fm._counter_bad(s, prev[0], prev[1], t, c)
            if why is not None:
                s.rejected.append((t, why, bytes(m.data).hex()))
                return []
        s.ok_t.append(t)
        s.ok_v.append(dict(merged))
        if s.name != fm.trigger:
            return []
        vals_at: dict[str, dict | None] = {}
        ident: dict[str, tuple] = {}
        for name, src in fm.sources.items():
            i = len(src.ok_t) - 1
            vals_at[name] = fm._values_at(src, i, t)
            if vals_at[name] is not None:
                ident[name] = (i, 0)
        return self.emit(t, vals_at, ident, set())


def _cycle_s(t: Any) -> float | None:
    """A message's cycle from its arrival times: the median of the intervals near the
    shortest usual one (the 10th percentile), so lost frames do not lengthen it."""
    import numpy as np

    d = np.diff(t)
    d = d[d > 0]
    if len(d) < 10:
        return None
    p10 = float(np.percentile(d, 10))
    return float(np.median(d[d <= 1.5 * p10]))


@dataclass
class Gap:
    message: str
    a: float
    b: float
    kind: str  # capture | silent
    rate: int  # the log's frame rate during the gap, /s


@dataclass
class Trace:
    frames: int = 0
    t0: float | None = None
    t_last: float = 0.0
    other: int = 0
    other_channel: int = 0
    untranslated: int = 0
    times: array = field(default_factory=lambda: array("d"))
    usual_rate: float = 0.0  # the bus's, every ID at its cycle, /s
    log_rate: float = 0.0  # the log's mean, /s
    by_id: dict[int, array] = field(default_factory=dict)
    gaps: list[Gap] = field(default_factory=list)
    capture: list[tuple[float, float]] = field(default_factory=list)
    bridged_cycles: int = 0
    stale: dict[str, int] = field(default_factory=dict)
    ref_t: list[float] = field(default_factory=list)
    ref_v: list[float] = field(default_factory=list)

    def in_capture_gap(self, t: float, after_s: float = 0.0) -> bool:
        for a, b in self.capture:
            if a <= t <= b + after_s:
                return True
        return False


def load_foreign_map(path: str | Path, contract: Contract, cfg: Any = None) -> ForeignMap:
    from abs_common.errors import UserError

    if not Path(path).exists():
        raise UserError(f"{path}: signal map not found", 2)
    return ForeignMap(path, contract, cfg)


MAP_HELP = """\
Signal map (abs-node replay LOG --map MAP.yaml): another vehicle's bus as this project's
sensor messages. Full page with the worked example: docs/replay-maps.md
(the RAV4 map: configs/maps/rav4_2019.yaml).

dbc: FILE.dbc            the foreign DBC, relative to the map (cantools, strict=False)
channel: can0            only frames of this log channel (multi-bus logs); default all
period_ms: 10            the control period; default the trigger message's cycle
gaps: bridge | live      capture gaps (frames the logger lost): bridge the node across
                         them, or let it react as live (timeouts, faults); --gaps overrides
reference: {source: SPEED.SPEED, unit: km/h}
                         a vehicle speed of the log to compare the estimate with
sources:                 per foreign message (all keys optional)
  MESSAGE:
    cycle_ms: 20         default: the DBC's GenMsgCycleTime, else measured from the log
    timeout_ms: 100      default: 5 cycles (at least cycle + 20 ms); a source older than
                         this makes the messages that need it stop (the node times out)
    checksum: {kind: toyota|xor|sae_j1850|crc8_h2f|honda, signal: CHECKSUM}
    counter: {signal: COUNTER, modulo: 16, max_step: 1}
                         frames failing either are dropped and listed in the report
    bridge: line | hold  across its capture gaps: interpolate (default for the trigger)
                         or hold the last values (default for the others)
messages:                this project's sensor messages (WHEEL_SPEEDS, VEHICLE_MOTION,
  WHEEL_SPEEDS:          BRAKE_STATUS); every payload signal must be mapped
    trigger: MESSAGE     the foreign message whose frames step the node (default: the
                         first source of WHEEL_SPEEDS); every trigger frame makes one
                         WHEEL_SPEEDS; the other messages follow each new source frame
    message: MESSAGE     optional: the message of bare signal names below
    signals:
      SIGNAL: one of
        {source: MSG.SIG}                 one foreign signal (multiplexed ones too)
        {mean|min|max: [MSG.A, MSG.B]}    a function of several (any messages)
        {select: [MSG.A, MSG.B]}          the first present (multiplexed pages)
        {value: 0}                        a constant
      with optional
        scale: 1.0, offset: 0.0           linear, applied to the raw value first
        unit: km/h|kph|m/s|mph|rad/s|rpm|deg/s|m/s^2|m/s2|g|bar|kPa|MPa|psi
                                          converted to this project's signal's unit
                                          (a speed to a wheel's rad/s with the config's radius)
        enum: [1, 2] or [NAME, ...]       1 if the value is one of these, else 0 (a flag)
Removed: crc:/counter: at the top level (they checked nothing): use sources.MSG.checksum/counter.
The controller config for a car: profile: vehicle (docs/replay-maps.md, "The vehicle profile").
"""
