"""PID controller in the paper's (ISA / standard) form with explicit time steps.

  e = r - y
  u = Kp [ e + (1/Ti) integral(e dt) + Td de/dt ]

Discretisation for a step of dt (s):
  P_k = Kp e_k
  I_k = I_{k-1} + (Kp / Ti) e_k dt                 (backward rectangle: includes e_k)
  D_k = Kp Td d_k,  d_k = (Tf d_{k-1} + (v_k - v_{k-1})) / (Tf + dt)
        (backward-Euler of v s / (Tf s + 1)); v = e, or v = -y for derivative on measurement
        so a set-point step gives no derivative kick. Tf defaults to Td / 10.
  u_k = sat(P_k + I_k + D_k, u_min, u_max)

Anti-windup:
  'back_calculation': I_k += min(dt / Tt, 1) (u_k - v_k), Tt defaults to sqrt(Ti Td) (Ti if
      Td = 0); min(., 1) keeps the correction stable for dt > Tt (then it is exact clamping).
  'conditional': I is not advanced while the output is saturated and e pushes it further.
  'none': plain integration.

Defaults Kp = 0.44, Ti = 4 s, Td = 2.5 s are the paper's tuned values (its time unit is not
stated; here s). Ti = inf disables the integral term. No clock reads, no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import math
from typing import Optional

ANTI_WINDUP_MODES = ('back_calculation', 'conditional', 'none')


@dataclass(frozen=True)
class PidGains:
    """Gains and limits of :class:`Pid`.

    kp (output units per error unit), ti (s, > 0, inf disables I), td (s, >= 0),
    derivative_filter_tau (s, >= 0; None: td / 10), output_min / output_max,
    anti_windup ('back_calculation' | 'conditional' | 'none'), tracking_time (s, > 0; None:
    sqrt(ti td), or ti when td = 0), derivative_on_measurement (True: D acts on -y).
    """

    kp: float = 0.44
    ti: float = 4.0
    td: float = 2.5
    derivative_filter_tau: Optional[float] = None
    output_min: float = -math.inf
    output_max: float = math.inf
    anti_windup: str = 'back_calculation'
    tracking_time: Optional[float] = None
    derivative_on_measurement: bool = True

    def with_limits(self, lo: float, hi: float) -> 'PidGains':
        """Copy with output limits (lo, hi)."""
        return replace(self, output_min=lo, output_max=hi)


def _is_num(x: object) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and not math.isnan(x)


def validate_gains(g: PidGains) -> list[str]:
    """Reasons why the gains are unusable (empty list: usable). NaN is always refused."""
    reasons = []
    if not (_is_num(g.kp) and math.isfinite(g.kp) and g.kp >= 0.0):
        reasons.append('kp must be finite and >= 0, got %r' % (g.kp,))
    if not (_is_num(g.ti) and g.ti > 0.0):
        reasons.append('ti must be > 0 (inf disables the integral), got %r' % (g.ti,))
    if not (_is_num(g.td) and math.isfinite(g.td) and g.td >= 0.0):
        reasons.append('td must be finite and >= 0, got %r' % (g.td,))
    tau = g.derivative_filter_tau
    if tau is not None and not (_is_num(tau) and math.isfinite(tau) and tau >= 0.0):
        reasons.append('derivative_filter_tau must be finite and >= 0, got %r' % (tau,))
    tt = g.tracking_time
    if tt is not None and not (_is_num(tt) and tt > 0.0):
        reasons.append('tracking_time must be > 0, got %r' % (tt,))
    if not (_is_num(g.output_min) and _is_num(g.output_max)):
        reasons.append('output limits must not be NaN')
    elif g.output_min > g.output_max:
        reasons.append('output_min %r > output_max %r' % (g.output_min, g.output_max))
    if g.anti_windup not in ANTI_WINDUP_MODES:
        reasons.append('anti_windup must be one of %s, got %r'
                       % (ANTI_WINDUP_MODES, g.anti_windup))
    return reasons


class Pid:
    """Standard-form PID with filtered derivative, anti-windup and output limits."""

    def __init__(self, gains: Optional[PidGains] = None) -> None:
        self._gains = PidGains()
        self.set_gains(gains or PidGains())
        self.reset()

    @property
    def gains(self) -> PidGains:
        """The gains in use."""
        return self._gains

    @property
    def integral(self) -> float:
        """Integral term I (output units)."""
        return self._i

    @property
    def output(self) -> float:
        """Last (saturated) output."""
        return self._u

    @property
    def saturated(self) -> bool:
        """True if the last unsaturated output was outside the limits."""
        return self._sat

    def set_gains(self, gains: PidGains) -> None:
        """Replace the gains; raises ValueError with the reasons if they are invalid.

        The integral term is kept in output units, so a gain change causes no bump.
        """
        reasons = validate_gains(gains)
        if reasons:
            raise ValueError('invalid PID gains: ' + '; '.join(reasons))
        self._gains = gains
        g = gains
        self._tf = g.td / 10.0 if g.derivative_filter_tau is None else g.derivative_filter_tau
        if g.tracking_time is not None:
            self._tt = g.tracking_time
        elif g.td > 0.0 and math.isfinite(g.ti):
            self._tt = math.sqrt(g.ti * g.td)
        else:
            self._tt = g.ti

    def reset(self, integral: float = 0.0) -> None:
        """Clear the derivative history and set the integral term (output units)."""
        self._i = float(integral)
        self._d = 0.0
        self._v_prev: Optional[float] = None
        self._u = 0.0
        self._sat = False

    def update(self, setpoint: float, measurement: float, dt: float) -> float:
        """One step with error e = setpoint - measurement over dt (s); returns u."""
        if not (math.isfinite(setpoint) and math.isfinite(measurement)):
            raise ValueError('setpoint and measurement must be finite')
        e = setpoint - measurement
        v = -measurement if self._gains.derivative_on_measurement else e
        return self._step(e, v, dt)

    def update_error(self, error: float, dt: float) -> float:
        """One step from the error alone (derivative on error); returns u."""
        if not math.isfinite(error):
            raise ValueError('error must be finite')
        return self._step(error, error, dt)

    def _step(self, e: float, v: float, dt: float) -> float:
        if not (math.isfinite(dt) and dt > 0.0):
            raise ValueError('dt must be finite and > 0, got %r' % (dt,))
        g = self._gains
        p = g.kp * e
        if self._v_prev is not None and g.td > 0.0:
            self._d = (self._tf * self._d + (v - self._v_prev)) / (self._tf + dt)
        self._v_prev = v
        d = g.kp * g.td * self._d
        i_new = self._i + (g.kp / g.ti) * e * dt if math.isfinite(g.ti) else self._i
        raw = p + i_new + d
        u = min(max(raw, g.output_min), g.output_max)
        self._sat = u != raw
        if g.anti_windup == 'back_calculation':
            alpha = min(dt / self._tt, 1.0) if math.isfinite(self._tt) else 0.0
            i_new += alpha * (u - raw)
        elif g.anti_windup == 'conditional' and self._sat:
            # Hold the integrator only if this error would drive it deeper into saturation.
            if (raw > g.output_max and e > 0.0) or (raw < g.output_min and e < 0.0):
                i_new = self._i
        self._i = i_new
        self._u = u
        return u
