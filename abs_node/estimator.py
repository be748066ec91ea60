"""Vehicle speed from the wheel speeds and the longitudinal accelerometer.

A Kalman filter on two states, the speed v and the accelerometer's bias b: v
integrates the measured acceleration minus b (the sensor's known first-order lag
compensated: the integral of a lagged signal trails by tau times its value); a
wheel judged free rolling measures v (its rim speed), which corrects both. The
filter keeps their covariance, so the bias is learned as fast as the data allow
(not a fixed gain's slow, noisy running mean) and the speed's uncertainty grows
honestly with the time spent on the accelerometer alone.

During ABS control no wheel rolls free. On a long stop the uncertainty would grow
past what the slip needs, so the estimator asks for a probe
(``EstimatorState.probe``): the least-braked wheel, the rear, released until it
rolls free (spun up, and its pressure below ``probe_free_share`` of the one it was
braked with: on a low-mu road a bar or two still hold a wheel at about 1 % slip), is a
measurement again; the first one after a long integration also
tells the bias (the drift over the time since the last). A probe is asked for only
when the predicted error (2 sigma) reaches three quarters of the tolerance
(``probe_tolerance`` of the speed, at least ``probe_floor_mps``) and the vehicle is fast enough for it to
matter; on short stops there is none.

A wheel that turns faster than the estimate during braking (recovering) lifts the
estimate. The confidence (ABS_DIAG.EstConfidence) is 100 % at a speed uncertainty of
0 and falls with it (50 % at 0.35 m/s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import AbsConfig

G = 9.80665


@dataclass
class EstimatorState:
    v: float = 0.0  # estimated vehicle speed, m/s
    bias: float = 0.0  # estimated accelerometer bias, m/s^2
    p_vv: float = 0.0  # covariance of (v, b): var v, m^2/s^2
    p_vb: float = 0.0  # cov(v, b), m^2/s^3
    p_bb: float = 0.0  # var b, m^2/s^4
    a_prev: float = 0.0  # last accelerometer reading, m/s^2
    initialized: bool = False
    uncorrected_s: float = 0.0
    free_s: float = 0.0  # time the wheels have rolled free (corrections made)
    confidence: float = 0.0  # 0..100 %
    corrected: bool = False
    probe: bool = False  # the estimator asks for a probe: release the rear wheel until it rolls free
    probe_s: float = 0.0  # time into the probe
    probes: int = 0  # probes asked for in this run
    probe_free: int = 0  # consecutive samples the probed wheel has rolled free
    probe_spun: bool = False  # the probed wheel has spun up since its release
    probe_p0: float = 0.0  # the probed wheel's pressure as the probe began, bar
    r_learned: float = 0.0  # the free wheels' measurement noise seen in the innovations, m^2/s^2
    rim_prev: tuple[float, ...] = (0.0, 0.0)  # per channel
    rim_acc: tuple[float, ...] = (0.0, 0.0)  # low-passed wheel rim accelerations, m/s^2

    @classmethod
    def of(cls, n: int) -> "EstimatorState":
        """A start state for ``n`` channels."""
        return cls(rim_prev=(0.0,) * n, rim_acc=(0.0,) * n)

    @property
    def sigma_v(self) -> float:
        """The speed's standard uncertainty, m/s."""
        return math.sqrt(max(0.0, self.p_vv))


PROBE_WHEEL = 1  # the test cell's rear: the least-braked wheel (a car's: its first rear wheel)
SETTLE_S = 0.25  # free rolling after a start before the wheels tell the bias
PROBE_SAMPLES = 6  # free-rolling samples of the probed wheel that end a probe


class SpeedEstimator:
    def __init__(self, cfg: AbsConfig, channels: tuple | None = None) -> None:
        """``channels``: the contract's (default: the test cell's front and rear)."""
        e = cfg.estimator
        rear = [c.index for c in channels if c.axle == "rear"] if channels else [PROBE_WHEEL]
        self.n = len(channels) if channels else 2
        # the least-braked wheel (the rear proportioning valve sees to it), released for probes
        self.probe_wheel = rear[0]
        self.rear_pair = tuple(rear) if len(rear) == 2 else None
        # the sensor's first-order lag, plus half a period: AccelX is the mean over the last period
        self.tau = e.accel_lag_ms / 1000.0 + 0.5 * cfg.dt
        self.r = e.wheel_noise_mps**2
        self.q_v = e.accel_noise_mps2**2  # white acceleration error, (m/s^2)^2 per hertz: speed variance per second
        self.q_b = e.bias_drift_mps2**2  # per second (random-walk bias)
        self.p_bb0 = (e.initial_bias_g * G) ** 2
        self.free_bar = e.free_rolling_bar
        self.probe_share = e.probe_free_share
        self.spread = cfg.supervisor.max_wheel_spread
        self.acc_alpha = 0.2
        self.bias_limit = 0.2 * G  # a learned bias beyond 0.2 g is not a bias
        self.probe_on = e.probe
        self.probe_tol = e.probe_tolerance
        self.probe_floor = e.probe_floor_mps
        self.probe_min_speed = e.probe_min_speed_mps
        self.probe_max_s = e.probe_max_s

    def update(
        self,
        st: EstimatorState,
        rim: tuple[float, ...],
        accel_mps2: float,
        pressure_bar: tuple[float, ...],
        controlled: tuple[bool, ...],
        pedal: bool,
        dt: float,
    ) -> float:
        """One cycle; ``rim`` are the wheels' rim speeds (omega * radius), m/s;
        ``controlled``: the wheels under slip control (a probed wheel is not)."""
        if not st.initialized:
            st.v = max(rim) if max(rim) > 0 else 0.0
            st.a_prev = accel_mps2
            st.rim_prev = rim
            st.p_vv, st.p_vb, st.p_bb = self.r, 0.0, self.p_bb0
            st.initialized = True
        ra = tuple(
            st.rim_acc[i] + self.acc_alpha * ((rim[i] - st.rim_prev[i]) / dt - st.rim_acc[i]) for i in range(self.n)
        )
        st.rim_acc = ra  # type: ignore[assignment]
        st.rim_prev = rim
        # ---- predict: trapezoidal integral of the measured acceleration minus the bias,
        # plus tau times its change (the integral of a first-order-lagged signal trails by tau a)
        a = accel_mps2 - st.bias
        a_prev = st.a_prev - st.bias
        v_pred = st.v + 0.5 * (a + a_prev) * dt + self.tau * (accel_mps2 - st.a_prev)
        st.a_prev = accel_mps2
        # P <- F P F' + Q with F = [[1, -dt], [0, 1]]
        pvv = st.p_vv - 2.0 * dt * st.p_vb + dt * dt * st.p_bb + self.q_v * dt
        pvb = st.p_vb - dt * st.p_bb
        pbb = st.p_bb + self.q_b * dt
        # ---- the reference: free-rolling wheels
        pw = self.probe_wheel
        if st.probe and ra[pw] - a > 0.3 * G:
            st.probe_spun = True  # the released wheel spins up towards the vehicle's speed
        if st.probe and st.probe_s == 0.0:  # the probe's first cycle: the pressure it releases from
            st.probe_p0 = pressure_bar[pw]
        free = [
            not controlled[i]
            and pressure_bar[i] < (self._probe_free_bar(st) if st.probe and i == pw else self.free_bar)
            and abs(ra[i] - a) < 0.3 * G
            # a probed wheel has measured nothing before it has spun up (it still slips)
            and (not st.probe or i != pw or st.probe_spun)
            for i in range(self.n)
        ]
        ref = None
        fr = [rim[i] for i in range(self.n) if free[i]]
        if len(fr) >= 2:
            hi, lo = max(fr), min(fr)
            if hi - lo <= self.spread * max(hi, 1.0):
                ref = 0.5 * (hi + lo)
            else:  # wheels disagree: the slower one under traction, the faster one under braking
                ref = hi if pedal else lo
        elif fr:
            ref = fr[0]
        if ref is not None:
            err = ref - v_pred
            r = max(self.r, st.r_learned)
            s = pvv + r
            if abs(err) > 0.5 + 0.05 * ref + 4.0 * math.sqrt(s):
                # far off (start-up, a sensor back from a fault): snap to the wheels, keep the bias
                st.v = ref
                pvv, pvb = r, 0.0
            else:
                if st.free_s >= SETTLE_S:  # the wheels' own noise, from the innovations (forgetting over 2 s)
                    st.r_learned += min(1.0, dt / 2.0) * (max(0.0, err * err - pvv) - st.r_learned)
                k_v, k_b = pvv / s, pvb / s
                if st.free_s < SETTLE_S:  # the wheels' rolling slip settles after a start: no bias yet
                    k_b, pvb = 0.0, 0.0
                st.v = v_pred + k_v * err
                st.bias = max(-self.bias_limit, min(self.bias_limit, st.bias + k_b * err))
                pvv, pvb, pbb = (1.0 - k_v) * pvv, (1.0 - k_v) * pvb, pbb - k_b * pvb
            st.free_s += dt
            st.uncorrected_s = 0.0
            st.corrected = True
        else:
            st.v = v_pred
            st.uncorrected_s += dt
            st.corrected = False
            if pedal:  # a braked wheel faster than the estimate: the estimate is low, the wheel measures it
                # (not the probed wheel: spinning up, it is below the vehicle until it is free)
                top = max(rim[i] for i in range(self.n) if i != pw) if st.probe else max(rim)
                if top > st.v * 1.005:
                    k_v, k_b = pvv / (pvv + self.r), pvb / (pvv + self.r)
                    err = top / 1.005 - st.v
                    st.v = top / 1.005  # (at least: the vehicle is not slower than a braked wheel)
                    st.bias = max(-self.bias_limit, min(self.bias_limit, st.bias + k_b * err))
                    pvv, pvb, pbb = (1.0 - k_v) * pvv, (1.0 - k_v) * pvb, pbb - k_b * pvb
        st.p_vv, st.p_vb, st.p_bb = pvv, pvb, pbb
        if st.v < 0.0:
            st.v = 0.0
        self._probe(st, controlled, dt, ref is not None and free[pw])
        st.confidence = 100.0 * math.exp(-2.0 * st.sigma_v)
        return st.v

    def _probe(self, st: EstimatorState, controlled: tuple[bool, ...], dt: float, probed_free: bool) -> None:
        """Ask for a probe when the speed's uncertainty (2 sigma) passes three quarters of
        the tolerance during ABS control; end it once the probed wheel has measured the
        speed PROBE_SAMPLES times in a row (or after ``probe_max_s``)."""
        if st.probe:
            st.probe_s += dt
            st.probe_free = st.probe_free + 1 if probed_free else 0
            if st.probe_free >= PROBE_SAMPLES or st.probe_s >= self.probe_max_s:
                st.probe = False
            return
        if (
            self.probe_on
            and controlled[self.probe_wheel]
            and st.v > self.probe_min_speed
            and 2.0 * st.sigma_v > 0.75 * self._tolerance(st.v)
        ):
            st.probe, st.probe_s, st.probe_free, st.probe_spun = True, 0.0, 0, False
            st.probes += 1

    def _probe_free_bar(self, st: EstimatorState) -> float:
        """The pressure, bar, below which the probed wheel can roll free: free_rolling_bar, and
        where it was braked with more than that, probe_free_share of that pressure (a low-mu
        road's wheel slips about 1 % at a bar or two)."""
        p0 = st.probe_p0
        return min(self.free_bar, self.probe_share * p0) if p0 > self.free_bar else self.free_bar

    def _tolerance(self, v: float) -> float:
        return max(self.probe_tol * v, self.probe_floor)
