"""ROS-free simulator of the three-joint electromagnetically driven robot tuna.

Integration: classical fixed-step RK4 with step ``dt`` (default 1 ms). Inputs (voltages,
drive mode, prescription) are held over a call to :meth:`FishSimulator.step`. The stiffest
dynamics at the defaults are the hard stops on the lightest joint (k_stop / I ~ 1e5 s^-2,
omega*dt ~ 0.3) and the current limiter (dt / tau = 1); both are inside RK4's stability
region (|lambda dt| < 2.8). Smaller ``dt`` is needed for much stiffer stops.

Environments:
  'water'     free-floating chain in still water (all fluid forces of :mod:`model`).
  'air-pivot' no fluid forces (air drag neglected); the head turns on a frictionless (or
              damped, PivotParams.damping) vertical pivot fixed at the straight-body centre
              of gravity P, a distance d behind the head centre of mass. Reduced coordinates
              [psi, theta]: (x, y) = P + d e(psi), so u = B u_r with
              B[:, psi] = (-d sin psi, d cos psi, 1, 0...).

Joint modes:
  'em'    joint angles, rates and coil currents are states; voltages drive the coils.
  'ideal' joints follow a prescription exactly; only the head (base) is integrated,
          M_bb udot_b = Q_b - M_bj thetaddot (partitioned Kane equations). With the passive
          fin the free coordinates are the base and theta_f, F = (b, f), and the prescribed
          ones the n actuated joints, P = j:  M_FF udot_F = Q_F - M_FP thetaddot.

State vector: [base coordinates, (theta), {theta_f}, base momenta, (thetadot), {thetadot_f},
(currents), (coil temperatures)], the bracketed parts only in 'em' mode (temperatures stay at
ambient unless DisturbanceParams.heating), the braced ones only with the passive caudal fin
joint (BodyParams.fin_joint = 'passive'); base = (x_com, y_com, psi) in water, (psi) on the
pivot. The first half, [base, (theta), {theta_f}], are the integrated (free) coordinates.
The water state integrates the robot's CoM position (rigid masses) instead of the head's;
the head position is recovered from the shape, x = x_com - com_offset(psi, theta).
Base momenta p_b = dT/du_b (kinetic energy T incl. added mass) replace the base speeds, with
Hamilton's rates dp_b/dt = dT/dq_b + Q_ext,b. T does not depend on the head's position
(translation invariance), so the linear momentum P = (p_x, p_y) changes by the external
(fluid) force alone; p_psi, the angular momentum about the moving head point, also has
dT/dpsi = -(v_head x P)_z (:meth:`FishSimulator._pdot`). With the fluid off P is constant,
so RK4 conserves it to round-off whatever the stiffness of the internal (joint, stop, coil)
dynamics, and from rest the CoM velocity at every RK4 stage is exactly zero, so the
integrated CoM stays put to round-off as well.
Joint accelerations come from the full Kane system M udot = Q. The passive fin joint is
internal (a torque pair), so it leaves the base-momentum balance unchanged. Controllers,
coils and sensors see the n actuated joints only; the fin angle is read with
:meth:`FishSimulator.fin_angle`.

Kernel: with numba installed (``kernel=None`` auto, True to require it, False for the numpy
path; the environment variable TUNA_SIM_KERNEL=0 turns the automatic choice off),
:meth:`FishSimulator.step` integrates with the compiled kernel of
:mod:`fastmodel` (the same equations and RK4 scheme, equal to the numpy path to round-off);
ideal-joint prescriptions are then evaluated at every RK4 stage time before the call
(vectorised when the callable has ``vectorized = True``, as :func:`joints.travelling_wave`).
"""

import math
import os
from typing import Callable, Optional, Sequence, Tuple, Union

import numpy as np
from tuna_common.constants import BUS_VOLTAGE_V

from . import fastmodel
from .joints import EMJoints, held_prescription, Prescription
from .model import ChainModel
from .params import DisturbanceParams, FishParams
from .sensors import SensorModel, SensorReading


HeldSetPoint = Tuple[Sequence[float], Sequence[float], Sequence[float]]
PrescribedArg = Union[None, Prescription, HeldSetPoint]


class FishSimulator:
    """Planar tuna simulator: ``step`` integrates, read-outs report the current state."""

    def __init__(self, params: Optional[FishParams] = None, joints: str = 'em',
                 env: str = 'water', seed: int = 0, dt: float = 0.001,
                 kernel: Optional[bool] = None) -> None:
        if joints not in ('em', 'ideal'):
            raise ValueError("joints must be 'em' or 'ideal'")
        if env not in ('water', 'air-pivot'):
            raise ValueError("env must be 'water' or 'air-pivot'")
        self.params = params if params is not None else FishParams()
        self.joint_mode = joints
        self.env = env
        self.seed = seed
        self.dt = float(dt)
        model_params = self.params if env == 'water' else self.params.without_fluid()
        self.model = ChainModel(model_params)
        self.n = self.model.n
        self.nq = self.model.nq
        # Passive fin: one extra free hinge coordinate after the n actuated ones.
        self._nf = 1 if self.model.passive_fin else 0
        nj = self.n + self._nf
        self.em = EMJoints(self.params.joint, self.n, self.params.disturbance)
        self.sensors = SensorModel(self.params.sensors, seed)
        self._nb = 3 if env == 'water' else 1
        self._pivot_d = self.model.straight_cg_offset()
        self._pivot_damping = self.params.pivot.damping
        self._pivot_inertia = self.params.pivot.inertia
        self._ideal = joints == 'ideal'
        nr = self._nb + (0 if self._ideal else self.n) + self._nf
        self._nr = nr
        self._size = 2 * nr + (0 if self._ideal else 2 * self.n)
        self._deriv = self._deriv_ideal if self._ideal else self._deriv_em
        self._zero_tau = np.zeros(self.n)
        self._B = np.zeros((self.nq, self._nb + nj))
        self._B[3:, self._nb:] = np.eye(nj)
        # Reduced indices of the free coordinates in ideal mode (base, fin).
        self._free = np.r_[0:self._nb, self._nb + self.n:self._nb + nj]
        self._thdd: Optional[np.ndarray] = None
        if env == 'water':
            self._B[:3, :3] = np.eye(3)
        else:
            self._B[2, 0] = 1.0
        if kernel and not fastmodel.AVAILABLE:
            raise RuntimeError('the compiled kernel needs numba')
        if kernel is None:
            kernel = fastmodel.AVAILABLE and os.environ.get('TUNA_SIM_KERNEL', '1') != '0'
        self.uses_kernel = bool(kernel)
        if env == 'water':
            self._k_bt, self._k_sc = fastmodel.pack_model(self.model)
        else:
            self._k_bt, self._k_sc = fastmodel.pack_model(
                self.model, self._pivot_d, self._pivot_damping, self._pivot_inertia)
        self._k_key: Optional[tuple] = None
        self._k_dummy = np.zeros((1, 3, self.n))
        self.reset()
        if self.uses_kernel:
            # Load (or compile) the kernels now, not on the first step of a real-time or
            # lockstep loop (a first step that takes long gets published again).
            self._step_kernel(0)
            if not self._ideal:
                em, jt = self._kernel_joint_tables()
                fastmodel.integrate_command(self._y, 0, 0, self.dt, self.n, self._nb == 3,
                                            self._k_bt, self._k_sc, em, jt, self._volts, em,
                                            jt, self._volts, self._k_dummy, np.zeros(1))
            self.state()
            self.observe()

    # ------------------------------------------------------------------ state handling
    def reset(self) -> None:
        """Straight, resting fish; water: head CoM at the origin heading +x; air-pivot:
        pivot at the origin (head CoM at (d, 0)). Time, currents and sensor RNG reset."""
        self._k = 0
        self._energy = np.zeros(1)
        self._stage_power = 0.0
        self._y = np.zeros(self._size)
        if self._nb == 3:
            self._y[:2] = self.model.com(np.zeros(self.nq))
        if not self._ideal:
            self._y[2 * self._nr + self.n:] = self.params.disturbance.ambient_temp
        self._volts = np.zeros(self.n)
        self._presc: Prescription = held_prescription(0.0, np.zeros(self.n), np.zeros(self.n),
                                                      np.zeros(self.n))
        self.em.set_mode('cruise')
        self.sensors.reset(self.seed)

    def _full(self, t: float, y: np.ndarray
              ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, Optional[np.ndarray]]:
        """Full q, u, M(q), the reduced-to-full map B and Bdot u_r (None in water).

        Base speeds come from the base momenta: water M_bb u_b = p_b - M_bj thetadot;
        pivot (B^T M B)[0, :] u_r = p_psi (plus the turntable inertia on psi).
        """
        nb = self._nb
        nr = self._nr
        q = np.empty(self.nq)
        u = np.empty(self.nq)
        if self._ideal:
            th, thd, self._thdd = self._presc(t)
            if self._nf:
                n = self.n
                q[3:3 + n] = th
                u[3:3 + n] = thd
                q[3 + n] = y[nr - 1]
                u[3 + n] = y[2 * nr - 1]
            else:
                q[3:] = th
                u[3:] = thd
        else:
            q[3:] = y[nb:nr]
            u[3:] = y[nr + nb:2 * nr]
        pb = y[nr:nr + nb]
        bdu = None
        if nb == 3:
            # Integrated position is the CoM; J and M are translation invariant, so prepare
            # with the head at the origin and shift afterwards.
            q[0] = 0.0
            q[1] = 0.0
            q[2] = y[2]
            mass = self.model.prepare(q)
            off = self.model.cached_com()
            q[0] = y[0] - off[0]
            q[1] = y[1] - off[1]
            u[:3] = np.linalg.solve(mass[:3, :3], pb - mass[:3, 3:] @ u[3:])
        else:
            psi = y[0]
            d = self._pivot_d
            c = math.cos(psi)
            s = math.sin(psi)
            q[0] = d * c
            q[1] = d * s
            q[2] = psi
            mass = self.model.prepare(q)
            bmat = self._B
            bmat[0, 0] = -d * s
            bmat[1, 0] = d * c
            row = bmat[:, 0] @ mass @ bmat
            w = (pb[0] - row[1:] @ u[3:]) / (row[0] + self._pivot_inertia)
            u[0] = -d * s * w
            u[1] = d * c * w
            u[2] = w
            bdu = np.zeros(self.nq)
            bdu[0] = -d * c * w * w
            bdu[1] = -d * s * w * w
        return q, u, mass, self._B, bdu

    def _accel(self, u: np.ndarray, mass: np.ndarray, force: np.ndarray,
               bmat: np.ndarray, bdu: Optional[np.ndarray], thdd: Optional[np.ndarray]
               ) -> np.ndarray:
        """Reduced accelerations udot_r; with ``thdd`` the joints are prescribed."""
        nb = self._nb
        if bdu is None:
            mr, fr = mass, force
        else:
            mr = bmat.T @ mass @ bmat
            fr = bmat.T @ (force - mass @ bdu)
            fr[0] -= self._pivot_damping * u[2]
            mr[0, 0] += self._pivot_inertia
        if thdd is None:
            return np.linalg.solve(mr, fr)
        if not self._nf:
            return np.concatenate([np.linalg.solve(mr[:nb, :nb], fr[:nb] - mr[:nb, nb:] @ thdd),
                                   thdd])
        # Passive fin: free F = (base, theta_f), prescribed P = the n actuated joints.
        free = self._free
        pres = slice(nb, nb + self.n)
        out = np.empty(mr.shape[0])
        out[free] = np.linalg.solve(mr[np.ix_(free, free)], fr[free] - mr[free, pres] @ thdd)
        out[pres] = thdd
        return out

    def _pdot(self, u: np.ndarray, qext: np.ndarray, pb: np.ndarray) -> np.ndarray:
        """Base momentum rates, Hamilton's dp_b/dt = dT/dq_b + Q_ext,b.

        Water: p_b = (P_x, P_y, p_psi) are conjugate to the head's world position (x, y) and
        heading psi. T does not depend on x, y; at fixed speeds u it depends on psi through
        the head's velocity seen in the rotating bodies: dT/dpsi = -(v_head x P)_z with
        P = (p_x, p_y) the total linear momentum (added mass included), so
          dP/dt = Q_x,y,   dp_psi/dt = Q_psi - (u_x P_y - u_y P_x).
        Air pivot: the fish turns about a fixed point with no fluid, T does not depend on
        psi, dp_psi/dt = B_psi^T Q_ext - pivot damping * psidot.
        """
        if self._nb == 3:
            out = qext.copy()
            out[2] -= u[0] * pb[1] - u[1] * pb[0]
            return out
        return np.array([self._B[:3, 0] @ qext - self._pivot_damping * u[2]])

    def _base_rates(self, u: np.ndarray, dy: np.ndarray) -> None:
        """Rates of the integrated base coordinates: (CoM velocity, psidot) or psidot."""
        if self._nb == 3:
            dy[:2] = self.model.cached_com_velocity(u)
            dy[2] = u[2]
        else:
            dy[0] = u[2]

    def set_disturbance(self, disturbance: DisturbanceParams) -> None:
        """Replace the disturbance parameters from now on (state, incl. temperatures, kept).

        Switching heating on starts from the current temperature state (ambient if it was
        off all along)."""
        from dataclasses import replace
        self.params = replace(self.params, disturbance=disturbance)
        self.em.set_disturbance(disturbance)
        self._k_key = None

    @property
    def disturbance(self) -> DisturbanceParams:
        """Disturbance parameters in use."""
        return self.params.disturbance

    def _deriv_em(self, t: float, y: np.ndarray) -> np.ndarray:
        nr = self._nr
        nb = self._nb
        n = self.n
        q, u, mass, bmat, bdu = self._full(t, y)
        cur = y[2 * nr:2 * nr + n]
        temp = y[2 * nr + n:]
        qj = q[3:3 + n]
        uj = u[3:3 + n]
        tau, didt = self.em.evaluate(qj, uj, cur, self._volts, temp)
        self._stage_power = float(self.em.terminal_voltage(qj, uj, cur, didt, temp) @ cur)
        force, qext = self.model.forces(u, tau)
        dy = np.empty(self._size)
        self._base_rates(u, dy)
        dy[nb:nr] = u[3:]
        dy[nr:nr + nb] = self._pdot(u, qext, y[self._nr:self._nr + nb])
        dy[nr + nb:2 * nr] = self._accel(u, mass, force, bmat, bdu, None)[nb:]
        dy[2 * nr:2 * nr + n] = didt
        dy[2 * nr + n:] = self.em.thermal_rate(cur, temp)
        return dy

    def _deriv_ideal(self, t: float, y: np.ndarray) -> np.ndarray:
        nb = self._nb
        q, u, mass, bmat, bdu = self._full(t, y)
        force, qext = self.model.forces(u, self._zero_tau)
        dy = np.empty(self._size)
        self._base_rates(u, dy)
        if not self._nf:
            dy[nb:] = self._pdot(u, qext, y[self._nr:self._nr + nb])
            return dy
        nr = self._nr
        n = self.n
        dy[nb] = u[3 + n]
        dy[nr:nr + nb] = self._pdot(u, qext, y[self._nr:self._nr + nb])
        dy[nr + nb] = self._accel(u, mass, force, bmat, bdu, self._thdd)[nb + n]
        return dy

    # ------------------------------------------------------------------ integration
    def step_command(self, period: float, voltages: Optional[Sequence[float]],
                     drive_mode: str = 'cruise', delay: float = 0.0) -> None:
        """One control period with a command computed from the state at its start (em mode).

        The bridge keeps the previous command for ``delay`` s (transport and computation
        latency of the command, a multiple of dt, 0 <= delay <= period), then applies
        ``voltages`` for the rest of the period:
            V(t) = V_prev for t0 <= t < t0 + delay,  V for t0 + delay <= t < t0 + period.
        """
        if not 0.0 <= delay <= period:
            raise ValueError('delay must lie in [0, period]')
        if self.uses_kernel and not self._ideal:
            self._step_command_kernel(period, voltages, drive_mode, delay)
            return
        if delay > 0.0:
            self.step(delay, self._volts, self.em.mode)
        self.step(period - delay, voltages, drive_mode)

    def _step_command_kernel(self, period: float, voltages: Optional[Sequence[float]],
                             drive_mode: str, delay: float) -> None:
        # step_command straight on the kernel (the sweep's inner loop): the same two
        # segments as the generic path, without its per-call checks and conversions.
        n1, n2, em1, jt1, v1, em2, jt2 = self._command_segments(period, voltages, drive_mode,
                                                                delay)
        self._y = fastmodel.integrate_command(self._y, n1, n2, self.dt, self.n, self._nb == 3,
                                              self._k_bt, self._k_sc, em1, jt1, v1, em2, jt2,
                                              self._volts, self._k_dummy, self._energy)
        self._k += n1 + n2

    def _segment_steps(self, period: float, delay: float) -> Tuple[int, int]:
        """Steps (n1, n2) of dt in a control period of ``period`` s whose first ``delay`` s
        hold the previous command."""
        h = self.dt
        n1 = int(round(delay / h))
        n2 = int(round(period / h)) - n1
        if (abs(n1 * h - delay) > 1e-9 * max(1.0, delay)
                or abs((n1 + n2) * h - period) > 1e-9 * max(1.0, period)):
            raise ValueError('duration must be a non-negative multiple of dt')
        return n1, n2

    def _command_segments(self, period: float, voltages: Optional[Sequence[float]],
                          drive_mode: str, delay: float) -> tuple:
        """The kernel's two segments of a control period (em mode, kernel path): (n1 steps,
        n2 steps, E, JT and volts held from the previous command, E and JT of the new one);
        holds the new command (its volts are then ``self._volts``). The caller integrates
        and advances the step count by n1 + n2 (tuna_sim.batch does so for many cells)."""
        n1, n2 = self._segment_steps(period, delay)
        em1, jt1 = self._kernel_joint_tables()
        v1 = self._volts
        self._set_command(voltages, drive_mode)
        em2, jt2 = self._kernel_joint_tables()
        return n1, n2, em1, jt1, v1, em2, jt2

    def _set_command(self, voltages: Optional[Sequence[float]], drive_mode: str) -> None:
        """Hold the bridge command: drive mode and voltages clamped to +-v_bus (None: 0 V)."""
        if drive_mode != self.em.mode:
            self.em.set_mode(drive_mode)
        if voltages is None:
            self._volts = np.zeros(self.n)
        else:
            v = np.asarray(voltages, dtype=float)
            if v.shape != (self.n,):
                raise ValueError('expected %d voltages' % self.n)
            self._volts = self.em.clamp_voltage(v)

    def step(self, duration: float, voltages: Optional[Sequence[float]] = None,
             drive_mode: str = 'cruise', prescribed: PrescribedArg = None) -> None:
        """Advance the simulation by ``duration`` s (a whole number of ``dt`` steps, RK4).

        em mode: ``voltages`` (n,) bridge commands in V, clamped to +-v_bus and held
        (zero-order hold); None means 0 V. ``drive_mode`` 'cruise' or 'burst'.
        ideal mode: ``prescribed`` is either a callable f(t) -> (theta, thetadot,
        thetaddot) in absolute simulator time (kept for later calls), or a tuple of arrays
        (theta, thetadot, thetaddot) held as a constant-acceleration segment from the
        current time; None keeps the previous prescription (initially: straight, at rest).
        """
        nsteps = int(round(duration / self.dt))
        if nsteps < 0 or abs(nsteps * self.dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError('duration must be a non-negative multiple of dt')
        if self._ideal:
            if callable(prescribed):
                self._presc = prescribed
            elif prescribed is not None:
                th, thd, thdd = prescribed
                self._presc = held_prescription(self.t, th, thd, thdd)
        else:
            self._set_command(voltages, drive_mode)
        if nsteps == 0:
            return
        if self.uses_kernel:
            self._step_kernel(nsteps)
            return
        f = self._deriv
        h = self.dt
        y = self._y
        k0 = self._k
        for k in range(k0, k0 + nsteps):
            t = k * h
            k1 = f(t, y)
            p1 = self._stage_power
            k2 = f(t + 0.5 * h, y + 0.5 * h * k1)
            p2 = self._stage_power
            k3 = f(t + 0.5 * h, y + 0.5 * h * k2)
            p3 = self._stage_power
            k4 = f(t + h, y + h * k3)
            self._energy[0] += (h / 6.0) * (p1 + 2.0 * (p2 + p3) + self._stage_power)
            y = y + (h / 6.0) * (k1 + 2.0 * (k2 + k3) + k4)
        self._y = y
        self._k = k0 + nsteps

    def _kernel_joint_tables(self) -> Tuple[np.ndarray, np.ndarray]:
        key = (self.em.mode, self.em.d)
        k = self._k_key
        if k is None or k[0] != key[0] or k[1] is not key[1]:
            self._k_em, self._k_jt = fastmodel.pack_joints(self.em)
            self._k_key = key
        return self._k_em, self._k_jt

    def prescription_table(self, times: np.ndarray) -> np.ndarray:
        """(m, 3, n) table of the ideal prescription (theta, thetadot, thetaddot) at times."""
        f = self._presc
        if getattr(f, 'vectorized', False):
            th, thd, thdd = f(times)
            out = np.empty((times.size, 3, self.n))
            out[:, 0] = th
            out[:, 1] = thd
            out[:, 2] = thdd
            return out
        out = np.empty((times.size, 3, self.n))
        for j, t in enumerate(times):
            th, thd, thdd = f(float(t))
            out[j, 0] = th
            out[j, 1] = thd
            out[j, 2] = thdd
        return out

    def _step_kernel(self, nsteps: int) -> None:
        h = self.dt
        em, jt = self._kernel_joint_tables()
        if self._ideal:
            times = (2 * self._k + np.arange(2 * nsteps + 1)) * (0.5 * h)
            presc = self.prescription_table(times)
        else:
            presc = self._k_dummy
        self._y = fastmodel.integrate(self._y, nsteps, h, self.n, self._nb == 3, self._ideal,
                                      self._k_bt, self._k_sc, em, jt,
                                      np.ascontiguousarray(self._volts, dtype=float), presc,
                                      self._energy)
        self._k += nsteps

    @property
    def t(self) -> float:
        """Simulated time (s), an integer number of steps times dt (no drift)."""
        return self._k * self.dt

    # ------------------------------------------------------------------ read-outs
    def _prescribed_now(self) -> Tuple[np.ndarray, np.ndarray]:
        """Prescribed joint angles and rates now (ideal joints; zeros for em joints)."""
        if not self._ideal:
            return self._zero_tau, self._zero_tau
        th, thd, _ = self._presc(self.t)
        return np.asarray(th, dtype=float), np.asarray(thd, dtype=float)

    def state(self) -> Tuple[np.ndarray, np.ndarray]:
        """Full generalised coordinates q and speeds u (copies)."""
        if self.uses_kernel:
            th, thd = self._prescribed_now()
            return fastmodel.full_state(self._y, self.n, self._nb == 3, self._ideal,
                                        self._k_bt, self._k_sc, th, thd)
        q, u = self._full(self.t, self._y)[:2]
        return q.copy(), u.copy()

    def accelerations(self) -> np.ndarray:
        """Full udot at the current state and inputs."""
        q, u, mass, bmat, bdu = self._full(self.t, self._y)
        if self._ideal:
            tau = self._zero_tau
            thdd = self._presc(self.t)[2]
        else:
            n = self.n
            tau = self.em.evaluate(q[3:3 + n], u[3:3 + n], self.currents(), self._volts,
                                   self.coil_temperatures())[0]
            thdd = None
        force = self.model.forces(u, tau)[0]
        ud = bmat @ self._accel(u, mass, force, bmat, bdu, thdd)
        if bdu is not None:
            ud += bdu
        return ud

    def joint_angles(self) -> np.ndarray:
        """theta_1..theta_n (rad) of the actuated joints."""
        if self._ideal:
            return np.array(self._presc(self.t)[0], dtype=float)
        return self._y[self._nb:self._nb + self.n].copy()

    def joint_velocities(self) -> np.ndarray:
        """thetadot_1..thetadot_n (rad/s) of the actuated joints."""
        if self._ideal:
            return np.array(self._presc(self.t)[1], dtype=float)
        return self._y[self._nr + self._nb:self._nr + self._nb + self.n].copy()

    @property
    def passive_fin(self) -> bool:
        """True if the caudal fin hangs on its passive spring-damper joint."""
        return bool(self._nf)

    def fin_angle(self) -> float:
        """Passive fin joint angle theta_f relative to the last link (rad); 0 if rigid."""
        return float(self._y[self._nr - 1]) if self._nf else 0.0

    def fin_velocity(self) -> float:
        """Passive fin joint rate thetadot_f (rad/s); 0 if rigid."""
        return float(self._y[2 * self._nr - 1]) if self._nf else 0.0

    def fin_torque(self) -> float:
        """Passive fin joint torque tau_f on the fin (N m, spring + damper + stop); 0 if
        rigid."""
        if not self._nf:
            return 0.0
        return self.model.fin_torque(self.fin_angle(), self.fin_velocity())

    def currents(self) -> np.ndarray:
        """Bridge currents (A); zeros in ideal mode."""
        if self._ideal:
            return np.zeros(self.n)
        return self._y[2 * self._nr:2 * self._nr + self.n].copy()

    def coil_temperatures(self) -> np.ndarray:
        """Coil temperatures T_k (deg C); ambient in ideal mode or without heating."""
        if self._ideal:
            return np.full(self.n, self.params.disturbance.ambient_temp)
        return self._y[2 * self._nr + self.n:].copy()

    def torque_constants(self) -> np.ndarray:
        """Present torque constants k_t(theta, T) of the drive mode in use (N m/A)."""
        return self.em.torque_constant(self.joint_angles(), self.coil_temperatures())

    def joint_torques(self) -> np.ndarray:
        """Joint torques (N m): EM + friction + stops, or those the ideal joints need."""
        q, u = self.state()
        n = self.n
        if not self._ideal:
            return self.em.evaluate(q[3:3 + n], u[3:3 + n], self.currents(), self._volts,
                                    self.coil_temperatures())[0]
        ud = self.accelerations()
        mass, force = self.model.dynamics(q, u, self._zero_tau)
        return mass[3:3 + n] @ ud - force[3:3 + n]

    def head_pose(self) -> Tuple[float, float, float]:
        """(x, y, psi) of the head centre of mass in odom (m, m, rad)."""
        q = self.state()[0]
        return float(q[0]), float(q[1]), float(q[2])

    def head_velocity_body(self) -> Tuple[float, float, float]:
        """(vx, vy, omega) of the head centre of mass in base_link (m/s, m/s, rad/s)."""
        q, u = self.state()
        c = math.cos(q[2])
        s = math.sin(q[2])
        return (float(c * u[0] + s * u[1]), float(-s * u[0] + c * u[1]), float(u[2]))

    def forward_speed(self) -> float:
        """Instantaneous base_link forward velocity of the head centre of mass (m/s)."""
        return self.head_velocity_body()[0]

    def tail_tip_position(self) -> np.ndarray:
        """World position of the caudal fin's trailing tip (m)."""
        return self.model.tail_tip(self.state()[0])

    def head_tip_position(self) -> np.ndarray:
        """World position of the head's front tip (m)."""
        return self.model.head_tip(self.state()[0])

    def electrical_power(self) -> float:
        """Electrical input power sum_k V_k i_k (W), V the terminal voltage after chopping."""
        if self._ideal:
            return 0.0
        q, u = self.state()
        qj = q[3:3 + self.n]
        uj = u[3:3 + self.n]
        cur = self.currents()
        temp = self.coil_temperatures()
        _, didt = self.em.evaluate(qj, uj, cur, self._volts, temp)
        return float(self.em.terminal_voltage(qj, uj, cur, didt, temp) @ cur)

    def electrical_energy(self) -> float:
        """Electrical energy drawn by the coils since reset (J), integral of sum V_k i_k dt
        by the RK4 quadrature of the steps; 0 with ideal joints."""
        return float(self._energy[0])

    def observe(self) -> np.ndarray:
        """Kinematic snapshot (10,), world frame: CoM x, y; head x, y, psi; head tip x, y;
        caudal fin tip x, y (m, rad); head speed along its heading (m/s)."""
        if self.uses_kernel:
            th, thd = self._prescribed_now()
            return fastmodel.observe(self._y, self.n, self._nb == 3, self._ideal, self._k_bt,
                                     self._k_sc, th, thd)
        q, u = self.state()
        c, s = math.cos(q[2]), math.sin(q[2])
        return np.concatenate([self.model.com(q), q[:3], self.model.head_tip(q),
                               self.model.tail_tip(q), [c * u[0] + s * u[1]]])

    def com_position(self) -> np.ndarray:
        """Centre of mass of the robot (world, m)."""
        return self.model.com(self.state()[0])

    def angular_momentum(self) -> float:
        """Rigid-body angular momentum about the CoM (kg m^2/s), added mass excluded."""
        q, u = self.state()
        return self.model.angular_momentum(q, u)

    def read_sensors(self) -> SensorReading:
        """Sample Hall sensors, IMU and ground-truth odometry at the current state."""
        q, u = self.state()
        ud = self.accelerations()
        c = math.cos(q[2])
        s = math.sin(q[2])
        w = u[2]
        rx, ry = self.params.sensors.imu_offset
        acc = np.array([c * ud[0] + s * ud[1] - ud[2] * ry - w * w * rx,
                        -s * ud[0] + c * ud[1] + ud[2] * rx - w * w * ry])
        twist = np.array(self.head_velocity_body())
        return self.sensors.measure(self.t, q[3:3 + self.n], float(w), acc, q[:3], twist)


def pd_servo(kp: float, kd: float, v_bus: float = BUS_VOLTAGE_V
             ) -> Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]:
    """Helper PD position servo on voltage: V = clip(kp (ref - th) + kd (refdot - thd))."""
    def ctrl(ref: np.ndarray, refdot: np.ndarray, th: np.ndarray, thd: np.ndarray
             ) -> np.ndarray:
        return np.clip(kp * (ref - th) + kd * (refdot - thd), -v_bus, v_bus)
    return ctrl
