"""Vehicle speed from the wheel speeds and the longitudinal accelerometer.

A second-order observer: the estimate integrates the measured acceleration
minus a learned bias; while a wheel is judged free rolling its rim speed
corrects both the speed and the bias. During ABS control no wheel is free
rolling and the estimate runs on the accelerometer alone, so the bias must
have been learned before: it is learned whenever the wheels roll freely
(before the stop). A wheel that turns faster than the estimate during braking
(recovering) lifts the estimate. The accelerometer's known first-order lag is
compensated (the integral of a lagged signal trails by tau times its value).

The confidence is 100 % while corrected and decays with the time spent on
the accelerometer alone (time constant 10 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .config import AbsConfig

G = 9.80665


@dataclass
class EstimatorState:
    v: float = 0.0  # estimated vehicle speed, m/s
    bias: float = 0.0  # learned accelerometer bias, m/s^2
    a_prev: float = 0.0  # last accelerometer reading, m/s^2
    initialized: bool = False
    uncorrected_s: float = 0.0
    free_s: float = 0.0  # time the wheels have rolled free (corrections made)
    bias_avg: float = 0.0  # running mean of the learned bias, used while no wheel rolls free
    confidence: float = 0.0  # 0..100 %
    corrected: bool = False
    rim_prev: tuple[float, float] = (0.0, 0.0)
    rim_acc: tuple[float, float] = (0.0, 0.0)  # low-passed wheel rim accelerations, m/s^2


class SpeedEstimator:
    def __init__(self, cfg: AbsConfig) -> None:
        e = cfg.estimator
        # the sensor's first-order lag, plus half a period: AccelX is the mean over the last period
        self.tau = e.accel_lag_ms / 1000.0 + 0.5 * cfg.dt
        self.kc = e.correction_gain
        self.kb = e.bias_gain
        self.free_bar = e.free_rolling_bar
        self.spread = cfg.supervisor.max_wheel_spread
        self.acc_alpha = 0.2
        self.bias_limit = 0.2 * G  # a learned bias beyond 0.2 g is not a bias

    def update(
        self,
        st: EstimatorState,
        rim: tuple[float, float],
        accel_mps2: float,
        pressure_bar: tuple[float, float],
        controlled: tuple[bool, bool],
        pedal: bool,
        dt: float,
    ) -> float:
        """One cycle; ``rim`` are the wheels' rim speeds (omega * radius), m/s."""
        if not st.initialized:
            st.v = max(rim) if max(rim) > 0 else 0.0
            st.a_prev = accel_mps2
            st.rim_prev = rim
            st.initialized = True
        ra = tuple(
            st.rim_acc[i] + self.acc_alpha * ((rim[i] - st.rim_prev[i]) / dt - st.rim_acc[i]) for i in range(2)
        )
        st.rim_acc = ra  # type: ignore[assignment]
        st.rim_prev = rim
        bias = st.bias if st.corrected or st.free_s < 0.5 else st.bias_avg
        a = accel_mps2 - bias
        a_prev = st.a_prev - bias
        # trapezoidal integral of the measured acceleration, plus tau times its change:
        # the integral of a first-order-lagged signal trails the true one by tau * a
        v_pred = st.v + 0.5 * (a + a_prev) * dt + self.tau * (accel_mps2 - st.a_prev)
        st.a_prev = accel_mps2
        free = [
            not controlled[i]
            and pressure_bar[i] < self.free_bar
            and abs(ra[i] - a) < 0.3 * G
            for i in range(2)
        ]
        ref = None
        if free[0] and free[1]:
            hi, lo = max(rim), min(rim)
            if hi - lo <= self.spread * max(hi, 1.0):
                ref = 0.5 * (hi + lo)
            else:  # wheels disagree: the slower one under traction, the faster one under braking
                ref = hi if pedal else lo
        elif free[0] or free[1]:
            ref = rim[0] if free[0] else rim[1]
        if ref is not None:
            err = ref - v_pred
            if abs(err) > 0.5 + 0.05 * ref:  # far off (start-up, sensor recovered): snap to the wheels
                st.v = ref
            else:
                st.v = v_pred + self.kc * err
                st.bias = max(-self.bias_limit, min(self.bias_limit, st.bias - self.kb * err))
            st.free_s += dt
            # the observer's bias follows the wheel-speed noise; its running mean (time constant
            # 1 s, after it has converged) is what the accelerometer-only integration uses
            if st.free_s > 0.5:
                st.bias_avg += (st.bias - st.bias_avg) * min(1.0, dt / min(1.0, st.free_s - 0.5 + dt))
            else:
                st.bias_avg = st.bias
            st.uncorrected_s = 0.0
            st.corrected = True
        else:
            st.v = v_pred
            st.uncorrected_s += dt
            st.corrected = False
            if pedal:  # a recovering wheel faster than the estimate lifts it
                top = max(rim)
                if top > st.v * 1.005:
                    st.v = top / 1.005
        if st.v < 0.0:
            st.v = 0.0
        st.confidence = 100.0 * math.exp(-st.uncorrected_s / 10.0)
        return st.v
