"""Heading and yaw-rate control by a common zero-offset bias on all joints.

Bending every joint by the same bias b (rad) curves the body and turns the fish. The
controller is a PI law in "turn space" u (rad), mapped to the bias by a sign that has to be
calibrated on the robot or in simulation (which way a bent body turns depends on the
hydrodynamics, so it is a parameter, not an assumption):

  heading mode:   e = wrap(psi_ref - psi)            (rad, wrapped to [-pi, pi))
  yaw-rate mode:  e = r_ref - r                      (rad/s)
  u = Kp e + I,   I' = Ki e                          (I held while saturated, see below)
  b = turn_sign * sat(u, b_lo, b_hi)

The bias limits (b_lo, b_hi) come from :func:`bias_limits` so that every joint keeps
|offset_i + b| + amplitude_i <= joint_limit. Anti-windup is conditional integration: the
integrator only moves when the output is not saturated or when the error drives it back.
Pure class, explicit dt, no clock reads.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Optional, Sequence, Tuple


def wrap_angle(angle: float) -> float:
    """Wrap an angle (rad) to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def bias_limits(amplitudes: Sequence[float], offsets: Sequence[float], joint_limit: float,
                max_bias: float = math.inf) -> Tuple[float, float]:
    """Range (b_lo, b_hi) (rad) of a common bias b that keeps every joint inside its limit.

    Joint i needs -L <= o_i + b - A_i and o_i + b + A_i <= L, hence
    b_lo = max_i(-L + A_i - o_i), b_hi = min_i(L - A_i - o_i), both also clipped to
    [-max_bias, max_bias]. For a valid gait command b_lo <= 0 <= b_hi. If the command already
    violates the limits the range collapses to the single value closest to feasibility.
    """
    lo = -max_bias
    hi = max_bias
    for amp, off in zip(amplitudes, offsets):
        lo = max(lo, -joint_limit + amp - off)
        hi = min(hi, joint_limit - amp - off)
    if lo > hi:
        mid = 0.5 * (lo + hi)
        return mid, mid
    return lo, hi


@dataclass(frozen=True)
class HeadingControllerConfig:
    """Gains and limits of :class:`HeadingController`.

    kp (rad bias per rad of heading error), ki (rad bias per rad s), yaw_rate_kp
    (rad bias per rad/s), yaw_rate_ki (rad bias per rad), max_bias_rad (rad),
    turn_sign (+1: a positive bias yields a positive yaw rate; -1 otherwise). Default -1:
    measured on the simulator (ideal joints, Fig. 17 gait, bias +0.05 rad on every joint:
    the heading turns at -0.10 rad/s), i.e. bending the tail to the left turns the fish right.
    The gains are starting points (the paper gives none).
    """

    kp: float = 0.4
    ki: float = 0.05
    yaw_rate_kp: float = 0.15
    yaw_rate_ki: float = 0.3
    max_bias_rad: float = 0.25
    turn_sign: float = -1.0

    def validate(self) -> list[str]:
        """Reasons why the configuration is unusable (empty list: usable)."""
        reasons = []
        for name in ('kp', 'ki', 'yaw_rate_kp', 'yaw_rate_ki', 'max_bias_rad'):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0.0:
                reasons.append('%s must be finite and >= 0, got %r' % (name, value))
        if self.turn_sign not in (1.0, -1.0):
            reasons.append('turn_sign must be +1 or -1, got %r' % (self.turn_sign,))
        return reasons


class HeadingController:
    """PI controller from heading (or yaw-rate) error to a common offset bias (rad)."""

    def __init__(self, config: Optional[HeadingControllerConfig] = None) -> None:
        self._config = config or HeadingControllerConfig()
        reasons = self._config.validate()
        if reasons:
            raise ValueError('invalid heading controller config: ' + '; '.join(reasons))
        self._integral = 0.0
        self._bias = 0.0

    @property
    def config(self) -> HeadingControllerConfig:
        """The configuration in use."""
        return self._config

    @property
    def bias(self) -> float:
        """Last bias output (rad)."""
        return self._bias

    @property
    def integral(self) -> float:
        """Integrator state in turn space (rad)."""
        return self._integral

    def reset(self) -> None:
        """Clear the integrator and the output."""
        self._integral = 0.0
        self._bias = 0.0

    def update_heading(self, dt: float, heading: float, heading_ref: float,
                       limits: Optional[Tuple[float, float]] = None) -> float:
        """One PI step on the wrapped heading error; returns the bias (rad).

        dt (s) > 0; heading and heading_ref (rad, any branch); limits = (b_lo, b_hi) (rad),
        usually from :func:`bias_limits`; None means +-max_bias_rad.
        """
        error = wrap_angle(heading_ref - heading)
        return self._step(dt, error, self._config.kp, self._config.ki, limits)

    def update_yaw_rate(self, dt: float, yaw_rate: float, yaw_rate_ref: float,
                        limits: Optional[Tuple[float, float]] = None) -> float:
        """One PI step on the yaw-rate error (rad/s); returns the bias (rad)."""
        error = yaw_rate_ref - yaw_rate
        return self._step(dt, error, self._config.yaw_rate_kp, self._config.yaw_rate_ki, limits)

    def _step(self, dt: float, error: float, kp: float, ki: float,
              limits: Optional[Tuple[float, float]]) -> float:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError('dt must be finite and > 0, got %r' % (dt,))
        if not math.isfinite(error):
            raise ValueError('heading/yaw-rate inputs must be finite')
        cfg = self._config
        lo, hi = (-cfg.max_bias_rad, cfg.max_bias_rad) if limits is None else limits
        lo, hi = max(lo, -cfg.max_bias_rad), min(hi, cfg.max_bias_rad)
        if lo > hi:
            lo = hi = 0.5 * (lo + hi)
        # Work in turn space so the sign only appears once.
        if cfg.turn_sign < 0.0:
            lo, hi = -hi, -lo
        candidate = self._integral + ki * error * dt
        raw = kp * error + candidate
        out = min(max(raw, lo), hi)
        pushing_out = (raw > hi and error > 0.0) or (raw < lo and error < 0.0)
        if not pushing_out:
            self._integral = candidate
        # Keep the integrator itself inside the range so it never holds more than it can use.
        self._integral = min(max(self._integral, lo), hi)
        self._bias = cfg.turn_sign * out
        return self._bias


class GyroHeading:
    """Heading of the head from its gyro alone (the MPU6050 gives no absolute heading).

    psi(t) = integral of r dt (trapezoidal, rad; 0 at the first sample), with r the gyro's
    z rate (rad/s). The head yaws back and forth at the swing frequency, so the controller
    uses the mean of psi over the last swing period (``window_s``, s), and the mean yaw rate
    over it, (psi(t) - psi(t - window)) / window. Gyro bias makes psi drift (bias x time).
    """

    def __init__(self, window_s: float = 1.0 / 3.0) -> None:
        self._samples: list = []
        self._t: Optional[float] = None
        self._r = 0.0
        self._psi = 0.0
        self.window_s = window_s

    def add(self, t: float, yaw_rate: float) -> None:
        """A gyro sample r (rad/s) at time t (s); older or non-finite samples are ignored."""
        if not (math.isfinite(t) and math.isfinite(yaw_rate)):
            return
        if self._t is not None:
            if t <= self._t:
                return
            self._psi += 0.5 * (self._r + yaw_rate) * (t - self._t)
        self._t, self._r = t, yaw_rate
        self._samples.append((t, self._psi))
        cut = t - self.window_s
        while len(self._samples) > 2 and self._samples[1][0] <= cut:
            self._samples.pop(0)

    @property
    def ready(self) -> bool:
        return len(self._samples) >= 2

    def mean_heading(self) -> float:
        """Mean heading (rad) over the last window."""
        return sum(p for _, p in self._samples) / max(1, len(self._samples))

    def mean_yaw_rate(self) -> float:
        """Mean yaw rate (rad/s) over the last window."""
        (t0, p0), (t1, p1) = self._samples[0], self._samples[-1]
        return (p1 - p0) / (t1 - t0) if t1 > t0 else 0.0
