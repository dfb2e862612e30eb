"""Planar multibody model of the tuna chain (Kane's method, hand-written numeric form).

Bodies b = 0..n+1: head (0), links 1..n, caudal fin (n+1): rigid on link n, or (passive fin,
BodyParams.fin_joint = 'passive') on its own unactuated revolute joint at the end of link n.
Generalised coordinates q = [x, y, psi, theta_1..theta_n (, theta_f)] (m, m, rad, rad):
(x, y) is the head centre of mass in the world frame (odom), psi the head heading, theta_k
the angle of link k relative to body k-1, theta_f (passive fin only) the fin angle relative
to link n. Generalised speeds u = qdot. nj = n (rigid) or n + 1 (passive) hinge
coordinates, nq = nj + 3.

Geometry (every segment frame has x pointing forward along the spine):
  joint 1 at the head's rear end:      p_1 = r_0 - (l_0 / 2) e(psi)
  link k from joint k backwards:       c_k = p_k - (l_k / 2) e(phi_k)
                                       p_{k+1} = p_k - l_k e(phi_k)
  fin from p_{n+1} backwards:          c_f = p_{n+1} - (l_f / 2) e(phi_f)
with phi_k = psi + theta_1 + ... + theta_k, phi_f = phi_n (rigid) or phi_n + theta_f
(passive) and e(phi) = (cos phi, sin phi).

Partial velocities: for body b the body-frame twist is v_b = J_b(q) u (3 x nq); the
psi column is a rotation about r_0 and the theta_k column a rotation about p_k (for bodies
distal to joint k; theta_f: about p_{n+1}, the fin alone), i.e. [-(r_b - p)_y, (r_b - p)_x,
1] in world axes, rotated into the body.

Kane's equations  sum_b J_b^T (W_b - M_b vdot_b - g_b) + Q_tau = 0  give
  M(q) udot = Q(q, u, tau)
  M = sum_b J_b^T M_b J_b,   M_b = diag(m + m_ax, m + m_ay, I + I_a)  (body frame)
  Q = tau_gen + sum_b J_b^T (W_b - M_b Jdot_b u - g_b)
with W_b the external body-frame wrench at the centre (fluid + optional user wrench),
Jdot_b u the velocity-product part of the body-frame acceleration
  (R^T a_vp + omega (v_y, -v_x)),  a_vp = -sum_s omega_s^2 d_s  along the chain,
and g_b the Kirchhoff coupling of the added mass
  g_b = (-omega m'_y v_y, omega m'_x v_x, (m_ay - m_ax) v_x v_y),  m' = m + m_a.
Joint torque tau_k acts +tau_k on link k and -tau_k on body k-1, so its generalised force is
tau_k on theta_k alone. The passive fin's torque (see :class:`~tuna_sim.params.BodyParams`)
  tau_f = -k_f theta_f - c_f thetadot_f + tau_stop,f
acts the same way on the fin and link n, so it is added to Q on theta_f; it is part of the
model (evaluated from the q of :meth:`ChainModel.prepare` and u), while ``tau`` stays the n
actuated joint torques.
"""

import math
from typing import Optional, Tuple

import numpy as np

from .params import FishParams


class ChainModel:
    """Fast numeric evaluation of M(q) and Q(q, u, tau) for the planar chain."""

    def __init__(self, params: FishParams) -> None:
        self.params = params
        body = params.body
        segs = body.segments()
        n = len(segs) - 2
        self.n = n
        self.nb = n + 2
        # Passive fin: one more hinge coordinate, theta_f = q[3 + n], about p_{n+1}.
        self.passive_fin = body.passive_fin
        self.nj = n + 1 if self.passive_fin else n
        self.nq = self.nj + 3
        self.fin_k = body.fin_stiffness
        self.fin_c = body.fin_damping
        self.fin_stop = body.fin_stop
        self.fin_k_stop = body.fin_k_stop
        self.fin_c_stop = body.fin_c_stop
        self._qf = 0.0
        fl = params.fluid
        use_fluid = fl.enabled
        self.use_fluid = use_fluid
        m = np.array([s.mass for s in segs])
        inertia = np.array([s.inertia for s in segs])
        length = np.array([s.length for s in segs])
        self.mass = m
        self.inertia = inertia
        self.length = length
        self.total_mass = float(m.sum())
        # Added mass (zero when the fluid is off).
        may = np.zeros(self.nb)
        max_ = np.zeros(self.nb)
        ia = np.zeros(self.nb)
        if use_fluid and fl.added_mass:
            h = np.array([s.height for s in segs])
            may = fl.k_lateral * fl.rho * math.pi * (0.5 * h) ** 2 * length
            max_ = fl.k_axial * m
            max_[-1] = 0.0
            ia = may * length ** 2 / 12.0
        self.added_x = max_
        self.added_y = may
        self.added_i = ia
        self.mx = m + max_
        self.my = m + may
        self.mi = inertia + ia
        self.mdiag = np.stack([self.mx, self.my, self.mi], axis=1).ravel()
        # Drag gains 1/2 rho C S per segment.
        kx = np.zeros(self.nb)
        ky = np.zeros(self.nb)
        if use_fluid:
            kx = 0.5 * fl.rho * fl.cd_axial * np.array([s.s_axial for s in segs])
            ky = 0.5 * fl.rho * fl.cf_lateral * np.array([s.s_lateral for s in segs])
            if not fl.fin_segment_drag:
                kx[-1] = 0.0
                ky[-1] = 0.0
        self.kx = kx
        self.ky = ky
        fin = params.fin
        self.fin_on = use_fluid and fin.area > 0.0
        self.fin_gain = 0.5 * fl.rho * fin.area
        # Fin force point: offset from fin centre along fin x (forward positive).
        self.fin_ox = segs[-1].length * (0.5 - fin.force_point)
        # Chain step lengths for p_1..p_{n+1} and half lengths of bodies 1..n+1.
        self.step_len = np.concatenate([[0.5 * length[0]], length[1:n + 1]])
        self.half = 0.5 * length[1:]
        # Distal mask A[b, k]: body b moves with pivot k (k = 0: psi about r_0; k = n + 1,
        # passive fin only: theta_f about p_{n+1}).
        bi = np.arange(self.nb)[:, None]
        ki = np.arange(self.nj + 1)[None, :]
        self.mask = (bi >= ki).astype(float)
        self._jb = np.zeros((self.nb, 3, self.nq))
        self._jb[:, 2, 3:] = self.mask[:, 1:]
        self._jb[:, 2, 2] = 1.0
        self._w = np.zeros((self.nb, 3))

    # ------------------------------------------------------------------ kinematics
    def body_angles(self, q: np.ndarray) -> np.ndarray:
        """Heading phi_b of every body (rad): [psi, phi_1..phi_n, phi_f], phi_f = phi_n
        (rigid fin) or phi_n + theta_f (passive fin)."""
        n = self.n
        phi = np.empty(self.nb)
        phi[0] = q[2]
        phi[1:n + 1] = q[2] + np.cumsum(q[3:3 + n])
        if self.passive_fin:
            phi[n + 1] = phi[n] + q[3 + n]
        else:
            phi[n + 1] = phi[n]
        return phi

    def points(self, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """World positions: (phi, centres (nb, 2), joints p_1..p_{n+1} (n+1, 2), cos/sin).

        Returns phi (nb,), r (nb, 2), p (n+1, 2) and cs (2, nb) = (cos phi, sin phi).
        """
        phi = self.body_angles(q)
        c = np.cos(phi)
        s = np.sin(phi)
        n = self.n
        p = np.empty((n + 1, 2))
        p[:, 0] = q[0] - np.cumsum(self.step_len * c[:n + 1])
        p[:, 1] = q[1] - np.cumsum(self.step_len * s[:n + 1])
        r = np.empty((self.nb, 2))
        r[0, 0] = q[0]
        r[0, 1] = q[1]
        r[1:, 0] = p[:, 0] - self.half * c[1:]
        r[1:, 1] = p[:, 1] - self.half * s[1:]
        return phi, r, p, np.stack([c, s])

    def jacobians(self, q: np.ndarray) -> Tuple[np.ndarray, tuple]:
        """Body-frame partial velocities J (nb, 3, nq), plus the point data of :meth:`points`.

        Returns a view of an internal buffer: copy it before the next call if you keep it.
        """
        phi, r, p, cs = self.points(q)
        c, s = cs[0], cs[1]
        # Pivots r_0, p_1..p_nj (p_{n+1} only with the passive fin).
        nj = self.nj
        piv_x = np.concatenate([[q[0]], p[:nj, 0]])
        piv_y = np.concatenate([[q[1]], p[:nj, 1]])
        dx = (r[:, 0:1] - piv_x[None, :]) * self.mask
        dy = (r[:, 1:2] - piv_y[None, :]) * self.mask
        jb = self._jb
        cc = c[:, None]
        ss = s[:, None]
        # World linear columns: (-dy, dx); body frame: R^T (-dy, dx).
        jb[:, 0, 0] = c
        jb[:, 0, 1] = s
        jb[:, 1, 0] = -s
        jb[:, 1, 1] = c
        jb[:, 0, 2:] = -cc * dy + ss * dx
        jb[:, 1, 2:] = ss * dy + cc * dx
        return jb, (phi, r, p, cs)

    # ------------------------------------------------------------------ dynamics
    def dynamics(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray,
                 wrench: Optional[np.ndarray] = None) -> Tuple[np.ndarray, np.ndarray]:
        """Mass matrix M (nq, nq) and generalised force Q (nq,) with M udot = Q.

        ``tau`` (n,) are the actuated joint torques (N m); the passive fin's spring-damper is
        added by the model. ``wrench`` (nb, 3) an optional extra body-frame wrench
        (f_x, f_y, m_z) at each body centre (N, N m).
        """
        mass = self.prepare(q)
        return mass, self.forces(u, tau, wrench)[0]

    def prepare(self, q: np.ndarray) -> np.ndarray:
        """Evaluate and cache the kinematics at q; return M(q) = sum_b J_b^T M_b J_b."""
        jb, pts = self.jacobians(q)
        self._pts = pts
        if self.passive_fin:
            self._qf = float(q[3 + self.n])
        jr = jb.reshape(3 * self.nb, self.nq)
        self._jr = jr
        return jr.T @ (self.mdiag[:, None] * jr)

    def forces(self, u: np.ndarray, tau: np.ndarray, wrench: Optional[np.ndarray] = None
               ) -> Tuple[np.ndarray, np.ndarray]:
        """Generalised forces at the q of the last :meth:`prepare` call.

        Returns (Q, Q_ext_base): Q (nq,) is the full right-hand side of M udot = Q (external,
        joint and velocity-product terms); Q_ext_base (3,) = sum_b J_b[:, :3]^T W_b is the
        external (fluid + user wrench) part on x, y, psi. The base momenta p_b = dT/du_b
        obey dp_b/dt = Q_ext_base + dT/dq_b, where only dT/dpsi = -(v_head x P)_z is nonzero
        (see FishSimulator._pdot).
        """
        n = self.n
        phi, r, p, cs = self._pts
        c, s = cs[0], cs[1]
        jr = self._jr
        v = (jr @ u).reshape(self.nb, 3)     # body-frame twists
        vx = v[:, 0]
        vy = v[:, 1]
        w = v[:, 2]
        # Velocity-product accelerations in world axes: a_vp = sum omega_s^2 * step vector.
        ws = w[:n + 1]
        stp = ws * ws * self.step_len
        ax = np.empty(self.nb)
        ay = np.empty(self.nb)
        ax[0] = 0.0
        ay[0] = 0.0
        hw = self.half * w[1:] * w[1:]
        ax[1:] = np.cumsum(stp * c[:n + 1]) + hw * c[1:]
        ay[1:] = np.cumsum(stp * s[:n + 1]) + hw * s[1:]
        axb = c * ax + s * ay + w * vy
        ayb = -s * ax + c * ay - w * vx
        ext = self._w
        ext[:] = 0.0
        if self.use_fluid:
            ext[:, 0] = -self.kx * vx * np.abs(vx)
            ext[:, 1] = -self.ky * vy * np.abs(vy)
            if self.fin_on:
                self._fin_force(vx[-1], vy[-1] + w[-1] * self.fin_ox, ext)
        if wrench is not None:
            ext += wrench
        g = np.empty((self.nb, 3))
        g[:, 0] = ext[:, 0] - (self.mx * axb - w * self.my * vy)
        g[:, 1] = ext[:, 1] - (self.my * ayb + w * self.mx * vx)
        g[:, 2] = ext[:, 2] - (self.added_y - self.added_x) * vx * vy
        force = jr.T @ g.ravel()
        force[3:3 + n] += tau
        if self.passive_fin:
            force[3 + n] += self.fin_torque(self._qf, float(u[3 + n]))
        qext = jr[:, :3].T @ ext.ravel()
        return force, qext

    def fin_torque(self, theta_f: float, thetadot_f: float) -> float:
        """Passive fin joint torque on theta_f (N m), from link n onto the fin:
        tau_f = -k_f theta_f - c_f thetadot_f, minus k_s (|theta_f| - theta_s) sign(theta_f)
        + c_s thetadot_f while |theta_f| > theta_s (the hard stop)."""
        t = -self.fin_k * theta_f - self.fin_c * thetadot_f
        pen = abs(theta_f) - self.fin_stop
        if pen > 0.0:
            t -= self.fin_k_stop * math.copysign(pen, theta_f) + self.fin_c_stop * thetadot_f
        return t

    def cached_com(self) -> np.ndarray:
        """Centre of mass (world, m) at the q of the last :meth:`prepare` call."""
        return self.mass @ self._pts[1] / self.total_mass

    def cached_com_velocity(self, u: np.ndarray) -> np.ndarray:
        """CoM velocity (world, m/s) at the last prepared q: sum_b m_b R_b v_b / m."""
        v = (self._jr @ u).reshape(self.nb, 3)
        c, s = self._pts[3]
        return np.array([self.mass @ (c * v[:, 0] - s * v[:, 1]),
                         self.mass @ (s * v[:, 0] + c * v[:, 1])]) / self.total_mass

    def _fin_force(self, fvx: float, fvy: float, g: np.ndarray) -> None:
        """Add fin lift and drag (fin frame) to row -1 of ``g``.

        alpha = atan2(v_y, v_x); L = -1/2 rho A U C_L z x v; D = -1/2 rho A U C_D v.
        """
        fp = self.params.fin
        u2 = fvx * fvx + fvy * fvy
        if u2 <= 0.0:
            return
        speed = math.sqrt(u2)
        # sin 2a and cos 2a from the velocity components, no trig calls.
        s2 = 2.0 * fvx * fvy / u2
        c2 = (fvx * fvx - fvy * fvy) / u2
        cl = fp.k_lift * s2
        cd = fp.c_d0 + fp.k_drag * (1.0 - c2)
        k = self.fin_gain * speed
        fx = k * (cl * fvy - cd * fvx)
        fy = k * (-cl * fvx - cd * fvy)
        g[-1, 0] += fx
        g[-1, 1] += fy
        g[-1, 2] += self.fin_ox * fy

    # ------------------------------------------------------------------ read-outs
    def body_velocities_world(self, q: np.ndarray, u: np.ndarray
                              ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(r (nb, 2) centres, v (nb, 2) world velocities, omega (nb,)) of every body."""
        jb, (phi, r, p, cs) = self.jacobians(q)
        v = jb @ u
        c, s = cs[0], cs[1]
        vw = np.empty((self.nb, 2))
        vw[:, 0] = c * v[:, 0] - s * v[:, 1]
        vw[:, 1] = s * v[:, 0] + c * v[:, 1]
        return r, vw, v[:, 2].copy()

    def com(self, q: np.ndarray) -> np.ndarray:
        """Centre of mass of the robot (world, m), rigid-body masses only."""
        r = self.points(q)[1]
        return self.mass @ r / self.total_mass

    def angular_momentum(self, q: np.ndarray, u: np.ndarray) -> float:
        """Rigid-body angular momentum about the CoM (kg m^2/s), excluding the added mass.

        H = sum_b [I_b omega_b + m_b (r_b - r_c) x v_b].
        """
        r, vw, om = self.body_velocities_world(q, u)
        rc = self.mass @ r / self.total_mass
        d = r - rc
        return float(self.inertia @ om + self.mass @ (d[:, 0] * vw[:, 1] - d[:, 1] * vw[:, 0]))

    def linear_momentum(self, q: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Rigid-body linear momentum (kg m/s), excluding the added mass."""
        return self.mass @ self.body_velocities_world(q, u)[1]

    def kinetic_energy(self, q: np.ndarray, u: np.ndarray) -> float:
        """T = 1/2 u^T M(q) u including the added mass (J)."""
        mass = self.prepare(q)
        return 0.5 * float(u @ mass @ u)

    def head_tip(self, q: np.ndarray) -> np.ndarray:
        """World position of the head's front tip (m)."""
        h = 0.5 * self.length[0]
        return np.array([q[0] + h * math.cos(q[2]), q[1] + h * math.sin(q[2])])

    def tail_tip(self, q: np.ndarray) -> np.ndarray:
        """World position of the caudal fin's trailing tip (m)."""
        phi, r, p, cs = self.points(q)
        lf = self.length[-1]
        return np.array([p[-1, 0] - lf * cs[0, -1], p[-1, 1] - lf * cs[1, -1]])

    def straight_cg_offset(self) -> float:
        """Distance (m) from the straight-body CoM forward to the head centre of mass."""
        q = np.zeros(self.nq)
        return -float(self.com(q)[0])
