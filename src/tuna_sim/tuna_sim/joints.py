"""Electromagnetic joint electrics and mechanics, and prescribed (ideal) joint motion.

EM joint k (bridge current i_k, A):
  L_eq di/dt = V_eff - R_eq i - k_e(theta) thetadot,   V_eff = clip(V, -v_bus, v_bus)
  tau_em   = k_t(theta) i,   k_t = k_e = mode_k k0 (1 + k1 min(|theta|, theta_sat) / theta_ref)
Current limit: the bridge chops when |i| >= i_lim and the coil would charge further; this is
modelled as di/dt = -(|i| - i_lim) sign(i) / current_limit_tau instead, which pulls the
current back onto the limit within about a millisecond.
Joint torque on theta_k (N m):
  tau = tau_em - b thetadot - tau_c tanh(thetadot / w_c) + tau_stop
  tau_stop = -k_stop (|theta| - theta_stop) sign(theta) - c_stop thetadot
             (only while |theta| > theta_stop)
Disturbances (:class:`~tuna_sim.params.DisturbanceParams`, all zero by default):
  tau += tau_off - b_x thetadot - tau_cx tanh(thetadot / w_c)
and with coil heating, coil temperature T (deg C):
  k_t -> k_t (1 - alpha_kt (T - T_amb)),  R_eq -> R_eq (1 + alpha_r (T - T_amb)),
  dT/dt = speedup (i^2 R_eq(T) - (T - T_amb) / R_th) / C_th           (K/s)
"""

from typing import Callable, Optional, Tuple

import numpy as np

from .params import DisturbanceParams, EMJointParams, per_joint


class EMJoints:
    """Vectorised electrics/mechanics of ``n`` identical EM joints (plus disturbances)."""

    def __init__(self, params: EMJointParams, n: int,
                 disturbance: Optional[DisturbanceParams] = None) -> None:
        self.p = params
        self.n = n
        self.set_mode('cruise')
        self.v_eff = np.zeros(n)
        self.set_disturbance(disturbance if disturbance is not None else DisturbanceParams())

    def set_disturbance(self, d: DisturbanceParams) -> None:
        """Install disturbance parameters (per-joint values broadcast to n joints)."""
        self.d = d
        self.tau_offset = np.array(per_joint(d.offset_torque, self.n))
        self.viscous = self.p.viscous + np.array(per_joint(d.extra_viscous, self.n))
        self.coulomb = self.p.coulomb + np.array(per_joint(d.extra_coulomb, self.n))

    def set_mode(self, mode: str) -> None:
        """Select 'cruise' (one coil) or 'burst' (both coils in parallel)."""
        self.mode = mode
        self.r_eq, self.l_eq, self.mode_k, self.i_lim = self.p.mode_constants(mode)

    def _rise(self, temp: Optional[np.ndarray]) -> Optional[np.ndarray]:
        if temp is None or not self.d.heating:
            return None
        return np.asarray(temp, dtype=float) - self.d.ambient_temp

    def torque_constant(self, theta: np.ndarray, temp: Optional[np.ndarray] = None
                        ) -> np.ndarray:
        """k_t(theta, T) = mode_k k0 (1 + k1 min(|theta|, theta_sat) / theta_ref)
        (1 - alpha_kt (T - T_amb)) (N m/A); the thermal factor only with heating on."""
        p = self.p
        a = np.minimum(np.abs(theta), p.theta_sat)
        kt = self.mode_k * p.k0 * (1.0 + p.k1 * a / p.theta_ref)
        rise = self._rise(temp)
        if rise is not None:
            kt = kt * (1.0 - self.d.alpha_kt * rise)
        return kt

    def resistance(self, temp: Optional[np.ndarray] = None) -> np.ndarray:
        """R_eq(T) = R_eq (1 + alpha_r (T - T_amb)) (ohm), per joint."""
        rise = self._rise(temp)
        if rise is None:
            return np.full(self.n, self.r_eq)
        return self.r_eq * (1.0 + self.d.alpha_resistance * rise)

    def thermal_rate(self, current: np.ndarray, temp: np.ndarray) -> np.ndarray:
        """dT/dt = speedup (i^2 R_eq(T) - (T - T_amb) / R_th) / C_th (K/s); 0 without heating."""
        d = self.d
        if not d.heating:
            return np.zeros(self.n)
        loss = current * current * self.resistance(temp)
        return d.speedup * (loss - (temp - d.ambient_temp) / d.thermal_resistance) \
            / d.thermal_capacitance

    def clamp_voltage(self, volts: np.ndarray) -> np.ndarray:
        """H-bridge output |V| <= v_bus (V)."""
        vb = self.p.v_bus
        return np.minimum(np.maximum(volts, -vb), vb)

    def evaluate(self, theta: np.ndarray, thetadot: np.ndarray, current: np.ndarray,
                 volts: np.ndarray, temp: Optional[np.ndarray] = None
                 ) -> Tuple[np.ndarray, np.ndarray]:
        """Return (tau (N m), di/dt (A/s)) for clamped bridge voltages ``volts`` and coil
        temperatures ``temp`` (deg C; None: ambient)."""
        p = self.p
        kt = self.torque_constant(theta, temp)
        didt = (volts - self.resistance(temp) * current - kt * thetadot) / self.l_eq
        over = np.abs(current) - self.i_lim
        if np.any(over > 0.0):
            sgn = np.sign(current)
            chop = (over > 0.0) & (didt * sgn > 0.0)
            didt = np.where(chop, -over * sgn / p.current_limit_tau, didt)
        tau = (kt * current - self.viscous * thetadot
               - self.coulomb * np.tanh(thetadot / p.w_coulomb) + self.tau_offset)
        pen = np.abs(theta) - p.theta_stop
        if np.any(pen > 0.0):
            tau = tau - np.where(pen > 0.0, p.k_stop * pen * np.sign(theta)
                                 + p.c_stop * thetadot, 0.0)
        return tau, didt

    def terminal_voltage(self, theta: np.ndarray, thetadot: np.ndarray, current: np.ndarray,
                         didt: np.ndarray, temp: Optional[np.ndarray] = None) -> np.ndarray:
        """Effective coil terminal voltage L di/dt + R i + k_e thetadot (V) (after chopping)."""
        return (self.l_eq * didt + self.resistance(temp) * current
                + self.torque_constant(theta, temp) * thetadot)


Prescription = Callable[[float], Tuple[np.ndarray, np.ndarray, np.ndarray]]


def _column(t):
    """Scalar t unchanged; a 1-D array of times as a column (m, 1) for broadcasting."""
    if np.ndim(t) == 0:
        return t
    return np.asarray(t, dtype=float)[:, None]


def held_prescription(t0: float, theta: np.ndarray, thetadot: np.ndarray,
                      thetaddot: np.ndarray) -> Prescription:
    """Constant-acceleration segment from t0: theta(t) = th0 + thd0 dt + thdd0 dt^2 / 2.

    This is the zero-order hold of an (angle, velocity, acceleration) set point that stays
    kinematically consistent over the step. The returned f also accepts a 1-D array of times
    and then returns (m, n) arrays (``f.vectorized`` is True).
    """
    th0 = np.array(theta, dtype=float)
    thd0 = np.array(thetadot, dtype=float)
    thdd0 = np.array(thetaddot, dtype=float)

    def f(t):
        dt = _column(t) - t0
        return (th0 + thd0 * dt + 0.5 * thdd0 * dt * dt, thd0 + thdd0 * dt,
                thdd0 + 0.0 * dt)
    f.vectorized = True
    return f


def swing_prescription(t0: float, offsets, amplitudes, phases, omegas) -> Prescription:
    """Each joint on its own swing from t0: theta_k(t) = x_k + A_k sin(phi_k + w_k (t - t0)),
    with its velocity and acceleration (the ideal joints following the CPG's swing parameters
    over one period; a joint with no reference has x = A = w = 0: held straight). Evaluated
    one time at a time (the simulator's ideal-joint runs are bit for bit those before it).
    """
    off, amp, ph, w = (np.asarray(v, dtype=float) for v in (offsets, amplitudes, phases, omegas))

    def f(t: float):
        a = ph + w * (t - t0)
        sn, cn = np.sin(a), np.cos(a)
        return off + amp * sn, amp * w * cn, -amp * w * w * sn
    return f


def travelling_wave(freq: float, amplitudes, phase_lag: float,
                    offsets: Optional[np.ndarray] = None, ramp: float = 0.0) -> Prescription:
    """theta_k(t) = A_k sin(2 pi f t - (k - 1) phi) (+ offset), joint k+1 lagging joint k.

    ``ramp`` (s) > 0 multiplies the wave by a smooth start s(t) = sin^2(pi t / (2 ramp)) for
    t < ramp, so the head starts from rest without an acceleration jump. The returned f also
    accepts a 1-D array of times (``f.vectorized`` is True).
    """
    amp = np.asarray(amplitudes, dtype=float)
    n = amp.size
    lag = phase_lag * np.arange(n)
    off = np.zeros(n) if offsets is None else np.asarray(offsets, dtype=float)
    w = 2.0 * np.pi * freq

    def f(t):
        tc = _column(t)
        ph = w * tc - lag
        sn = np.sin(ph)
        cn = np.cos(ph)
        th = amp * sn
        thd = amp * w * cn
        thdd = -amp * w * w * sn
        if ramp > 0.0 and np.any(tc < ramp):
            a = np.pi / (2.0 * ramp)
            inside = tc < ramp
            s = np.where(inside, np.sin(a * tc) ** 2, 1.0)
            sd = np.where(inside, a * np.sin(2.0 * a * tc), 0.0)
            sdd = np.where(inside, 2.0 * a * a * np.cos(2.0 * a * tc), 0.0)
            thdd = s * thdd + 2.0 * sd * thd + sdd * th
            thd = s * thd + sd * th
            th = s * th
        return th + off, thd, thdd
    f.vectorized = True
    return f
