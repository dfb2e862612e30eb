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
"""

from typing import Callable, Optional, Tuple

import numpy as np

from .params import EMJointParams


class EMJoints:
    """Vectorised electrics/mechanics of ``n`` identical EM joints."""

    def __init__(self, params: EMJointParams, n: int) -> None:
        self.p = params
        self.n = n
        self.set_mode('cruise')
        self.v_eff = np.zeros(n)

    def set_mode(self, mode: str) -> None:
        """Select 'cruise' (one coil) or 'burst' (both coils in parallel)."""
        self.mode = mode
        self.r_eq, self.l_eq, self.mode_k, self.i_lim = self.p.mode_constants(mode)

    def torque_constant(self, theta: np.ndarray) -> np.ndarray:
        """k_t(theta) = mode_k k0 (1 + k1 min(|theta|, theta_sat) / theta_ref) (N m/A)."""
        p = self.p
        a = np.minimum(np.abs(theta), p.theta_sat)
        return self.mode_k * p.k0 * (1.0 + p.k1 * a / p.theta_ref)

    def clamp_voltage(self, volts: np.ndarray) -> np.ndarray:
        """H-bridge output |V| <= v_bus (V)."""
        vb = self.p.v_bus
        return np.clip(volts, -vb, vb)

    def evaluate(self, theta: np.ndarray, thetadot: np.ndarray, current: np.ndarray,
                 volts: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return (tau (N m), di/dt (A/s)) for clamped bridge voltages ``volts``."""
        p = self.p
        kt = self.torque_constant(theta)
        didt = (volts - self.r_eq * current - kt * thetadot) / self.l_eq
        over = np.abs(current) - self.i_lim
        if np.any(over > 0.0):
            sgn = np.sign(current)
            chop = (over > 0.0) & (didt * sgn > 0.0)
            didt = np.where(chop, -over * sgn / p.current_limit_tau, didt)
        tau = kt * current - p.viscous * thetadot - p.coulomb * np.tanh(thetadot / p.w_coulomb)
        pen = np.abs(theta) - p.theta_stop
        if np.any(pen > 0.0):
            tau = tau - np.where(pen > 0.0, p.k_stop * pen * np.sign(theta)
                                 + p.c_stop * thetadot, 0.0)
        return tau, didt

    def terminal_voltage(self, theta: np.ndarray, thetadot: np.ndarray, current: np.ndarray,
                         didt: np.ndarray) -> np.ndarray:
        """Effective coil terminal voltage L di/dt + R i + k_e thetadot (V) (after chopping)."""
        return self.l_eq * didt + self.r_eq * current + self.torque_constant(theta) * thetadot


Prescription = Callable[[float], Tuple[np.ndarray, np.ndarray, np.ndarray]]


def held_prescription(t0: float, theta: np.ndarray, thetadot: np.ndarray,
                      thetaddot: np.ndarray) -> Prescription:
    """Constant-acceleration segment from t0: theta(t) = th0 + thd0 dt + thdd0 dt^2 / 2.

    This is the zero-order hold of an (angle, velocity, acceleration) set point that stays
    kinematically consistent over the step.
    """
    th0 = np.array(theta, dtype=float)
    thd0 = np.array(thetadot, dtype=float)
    thdd0 = np.array(thetaddot, dtype=float)

    def f(t: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        dt = t - t0
        return th0 + thd0 * dt + 0.5 * thdd0 * dt * dt, thd0 + thdd0 * dt, thdd0
    return f


def travelling_wave(freq: float, amplitudes, phase_lag: float,
                    offsets: Optional[np.ndarray] = None, ramp: float = 0.0) -> Prescription:
    """theta_k(t) = A_k sin(2 pi f t - (k - 1) phi) (+ offset), joint k+1 lagging joint k.

    ``ramp`` (s) > 0 multiplies the wave by a smooth start s(t) = sin^2(pi t / (2 ramp)) for
    t < ramp, so the head starts from rest without an acceleration jump.
    """
    amp = np.asarray(amplitudes, dtype=float)
    n = amp.size
    lag = phase_lag * np.arange(n)
    off = np.zeros(n) if offsets is None else np.asarray(offsets, dtype=float)
    w = 2.0 * np.pi * freq

    def f(t: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        ph = w * t - lag
        sn = np.sin(ph)
        cn = np.cos(ph)
        th = amp * sn
        thd = amp * w * cn
        thdd = -amp * w * w * sn
        if ramp > 0.0 and t < ramp:
            a = np.pi / (2.0 * ramp)
            s = np.sin(a * t) ** 2
            sd = a * np.sin(2.0 * a * t)
            sdd = 2.0 * a * a * np.cos(2.0 * a * t)
            thdd = s * thdd + 2.0 * sd * thd + sdd * th
            thd = s * thd + sd * th
            th = s * th
        return th + off, thd, thdd
    return f
