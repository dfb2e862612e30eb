"""Symbolic reference derivations of the fish, used only by the tests.

:func:`derive_fish` / :func:`state_derivative`: the whole model (rigid bodies, added mass,
drag, fin lift and drag, passive fin, EM joints, air pivot) by Lagrange's equations, and the
simulator's state derivative from it, including the base momentum rates (differentiated
along the motion); the numba kernel and the numpy model are checked against it
(test_sympy_model.py). See :class:`SymbolicFish`.

:func:`derive`: the rigid chain with sympy.physics.mechanics.KanesMethod (fluid off), a
second, independent derivation of the geometry and inertia (checked against the first). The
same geometry as the numeric model, with rigid-body inertia only; external loads are a generic
body-frame wrench (f_x, f_y, m_z) at each body centre plus the joint torques tau_k applied
as +tau_k on link k and -tau_k on body k-1. Returns numeric callables for the dynamic part
M(q) udot = F(q, u, tau, wrench) of Kane's equations.

Passive fin (BodyParams.fin_joint = 'passive'): the fin frame is a further simple rotation
theta_f = q[n+3] about z of link n's frame, the fin centre is located from the joint point
p_{n+1} in the fin frame, and the spring-damper-stop torque
  tau_f = -k_f theta_f - c_f thetadot_f
          - [|theta_f| > theta_s] (k_s (theta_f - theta_s sign theta_f) + c_s thetadot_f)
is written here symbolically (Piecewise) and applied as +tau_f on the fin, -tau_f on link n.
"""

import math
from typing import Callable, Optional, Tuple

import numpy as np
import sympy as sp
from sympy.physics import mechanics as me

from .params import FishParams


def derive(params: FishParams) -> Tuple[Callable[..., np.ndarray], Callable[..., np.ndarray]]:
    """Derive (mass_matrix(q), forcing(q, u, tau, wrench)) for the chain of ``params``.

    q, u: (nq,) with nq = n + 3 (rigid fin) or n + 4 (passive fin), tau: (n,),
    wrench: (n+2, 3) body-frame (N, N, N m).
    """
    body = params.body
    segs = body.segments()
    n = len(segs) - 2
    passive = body.passive_fin
    nq = n + 4 if passive else n + 3
    q = me.dynamicsymbols('q0:%d' % nq)
    u = me.dynamicsymbols('u0:%d' % nq)
    tau = sp.symbols('tau0:%d' % n)
    wr = sp.symbols('w0:%d' % (3 * (n + 2)))
    frame_n = me.ReferenceFrame('N')
    origin = me.Point('O')
    origin.set_vel(frame_n, 0)
    frames = []
    f0 = frame_n.orientnew('A0', 'Axis', [q[2], frame_n.z])
    f0.set_ang_vel(frame_n, u[2] * frame_n.z)
    frames.append(f0)
    for k in range(1, n + 1):
        fk = frames[-1].orientnew('A%d' % k, 'Axis', [q[2 + k], frames[-1].z])
        fk.set_ang_vel(frames[-1], u[2 + k] * frames[-1].z)
        frames.append(fk)
    if passive:
        ff = frames[-1].orientnew('AF', 'Axis', [q[3 + n], frames[-1].z])
        ff.set_ang_vel(frames[-1], u[3 + n] * frames[-1].z)
        body_frames = frames + [ff]
    else:
        body_frames = frames + [frames[-1]]
    head = origin.locatenew('C0', q[0] * frame_n.x + q[1] * frame_n.y)
    head.set_vel(frame_n, u[0] * frame_n.x + u[1] * frame_n.y)
    centres = [head]
    joint = head.locatenew('P1', -sp.Rational(1, 2) * sp.nsimplify(segs[0].length)
                           * frames[0].x)
    joint.v2pt_theory(head, frame_n, frames[0])
    for b in range(1, n + 2):
        fr = body_frames[b]
        lb = sp.nsimplify(segs[b].length)
        c = joint.locatenew('C%d' % b, -lb / 2 * fr.x)
        c.v2pt_theory(joint, frame_n, fr)
        centres.append(c)
        if b <= n:
            nxt = joint.locatenew('P%d' % (b + 1), -lb * fr.x)
            nxt.v2pt_theory(joint, frame_n, fr)
            joint = nxt
    bodies = []
    loads = []
    for b, seg in enumerate(segs):
        fr = body_frames[b]
        inertia = (me.inertia(fr, 0, 0, sp.nsimplify(seg.inertia)), centres[b])
        bodies.append(me.RigidBody('B%d' % b, centres[b], fr, sp.nsimplify(seg.mass), inertia))
        loads.append((centres[b], wr[3 * b] * fr.x + wr[3 * b + 1] * fr.y))
        loads.append((fr, wr[3 * b + 2] * frame_n.z))
    for k in range(1, n + 1):
        loads.append((frames[k], tau[k - 1] * frame_n.z))
        loads.append((frames[k - 1], -tau[k - 1] * frame_n.z))
    if passive:
        th, thd = q[3 + n], u[3 + n]
        stop = sp.nsimplify(body.fin_stop)
        ks = sp.nsimplify(body.fin_k_stop)
        cs = sp.nsimplify(body.fin_c_stop)
        tau_f = (-sp.nsimplify(body.fin_stiffness) * th - sp.nsimplify(body.fin_damping) * thd
                 + sp.Piecewise((-ks * (th - stop) - cs * thd, th > stop),
                                (-ks * (th + stop) - cs * thd, th < -stop),
                                (0, True)))
        loads.append((body_frames[-1], tau_f * frame_n.z))
        loads.append((frames[n], -tau_f * frame_n.z))
    kde = [q[i].diff() - u[i] for i in range(nq)]
    kane = me.KanesMethod(frame_n, q_ind=q, u_ind=u, kd_eqs=kde)
    kane.kanes_equations(bodies, loads)
    mm = kane.mass_matrix
    fo = kane.forcing
    qs = sp.symbols('qs0:%d' % nq)
    us = sp.symbols('us0:%d' % nq)
    sub = dict(zip(q, qs))
    sub.update(dict(zip(u, us)))
    mm = me.msubs(mm, sub)
    fo = me.msubs(fo, sub)
    mm_f = sp.lambdify([qs], mm, 'numpy', cse=True)
    fo_f = sp.lambdify([qs, us, tau, wr], fo, 'numpy', cse=True)

    def mass_matrix(qv: np.ndarray) -> np.ndarray:
        return np.array(mm_f(list(qv)), dtype=float)

    def forcing(qv: np.ndarray, uv: np.ndarray, tv: np.ndarray, wv: np.ndarray) -> np.ndarray:
        return np.array(fo_f(list(qv), list(uv), list(tv), list(np.ravel(wv))),
                        dtype=float).ravel()
    return mass_matrix, forcing


# ---------------------------------------------------------------------------------------------
# The whole model: rigid bodies, fluid, passive fin, EM joints and the simulator's state.
# ---------------------------------------------------------------------------------------------

class SymbolicFish:
    """Numeric callables of an independent symbolic derivation of the whole simulated fish.

    Built by :func:`derive_fish` (Lagrange's equations, differentiated by sympy) from the laws
    as the parameter classes state them (:mod:`tuna_sim.params`), not from the numeric model:

    * kinetic energy T = sum_b [1/2 m_b |v_b|^2 + 1/2 I_b omega_b^2]
        + sum_b 1/2 (m_ax,b v_bx^2 + m_ay,b v_by^2 + I_a,b omega_b^2)  (J),
      (v_bx, v_by) the velocity of body b's centre in its own frame; the added masses by strip
      theory, m_ay = k_lateral rho pi (h/2)^2 l, m_ax = k_axial m (0 on the fin),
      I_a = m_ay l^2 / 12 (:class:`~tuna_sim.params.FluidParams`); air pivot: no fluid, plus
      the turntable's 1/2 I_p psidot^2;
    * Lagrange's equations d/dt dT/dqdot - dT/dq = Q, Q by virtual power of these loads:
      quadratic drag f = -1/2 rho (C_D S_x v_x |v_x|, C_F S_y v_y |v_y|) at the centres of the
      head and links (body axes); fin lift and drag at the fin's force point (the fraction
      ``force_point`` of the chord behind its leading edge), alpha = atan2(v_y, v_x),
      U = |v|, L = -1/2 rho A U^2 C_L(alpha) (z x v / U), D = -1/2 rho A U^2 C_D(alpha) v / U,
      C_L = k_lift sin 2 alpha, C_D = c_d0 + k_drag (1 - cos 2 alpha); joint torques
      +tau_k on link k, -tau_k on body k-1; the passive fin's spring-damper-stop pair
      (:class:`~tuna_sim.params.BodyParams`); air pivot: -c_p psidot on the head;
    * the head's momenta p_b = dT/dqdot_b (b the base: x, y, psi in water, psi on the pivot)
      and their time derivative along the motion, dp/dt = (dp/dq) qdot + (dp/dqdot) qddot,
      differentiated symbolically (no Hamilton form and no -(v x P) term is written here);
    * the rigid-body centre of mass r_c = sum_b m_b r_b / sum_b m_b and its Jacobian;
    * EM joint law (:mod:`tuna_sim.joints` docstring) per joint, with Piecewise current
      limit and stop: see :func:`em_joint`.

    Coordinates: water q = (x, y, psi, theta_1..n[, theta_f]) with (x, y) the head centre;
    air pivot q = (psi, theta_1..n[, theta_f]), the head centre at d e(psi) from the pivot at
    the origin, d the distance from the straight body's centre of mass to the head centre.
    """

    def __init__(self, n: int, nf: int, water: bool, pivot_d: float, fns: dict) -> None:
        self.n = n
        self.nf = nf
        self.water = water
        self.nb = 3 if water else 1
        self.nq = self.nb + n + nf
        self.pivot_d = pivot_d
        self._f = fns

    def at_q(self, q: np.ndarray) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(M(q) (nq, nq), r_c(q) (2,), dr_c/dq (2, nq)) in one evaluation."""
        mm, com, jac = self._f['q'](*q)
        return (np.array(mm, dtype=float), np.array(com, dtype=float).ravel(),
                np.array(jac, dtype=float))

    def at_qu(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray
              ) -> Tuple[np.ndarray, np.ndarray]:
        """(F(q, qdot, tau) (nq,), dp/dq (nb, nq)) in one evaluation."""
        fo, dpq = self._f['qu'](*q, *u, *tau)
        return np.array(fo, dtype=float).ravel(), np.array(dpq, dtype=float)

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) (nq, nq) of Lagrange's equations M qddot = F."""
        return self.at_q(q)[0]

    def forcing(self, q: np.ndarray, u: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """F(q, qdot, tau) (nq,): every term of Lagrange's equations but M qddot."""
        return self.at_qu(q, u, tau)[0]

    def momentum_jacobians(self, q: np.ndarray, u: np.ndarray
                           ) -> Tuple[np.ndarray, np.ndarray]:
        """(dp/dq (nb, nq), dp/dqdot (nb, nq)) of the base momenta p = dT/dqdot_base;
        dp/dqdot is the base rows of M."""
        return self.at_qu(q, u, np.zeros(self.n))[1], self.at_q(q)[0][:self.nb]

    def com(self, q: np.ndarray) -> np.ndarray:
        """Rigid-body centre of mass (world, m)."""
        return self.at_q(q)[1]

    def com_jacobian(self, q: np.ndarray) -> np.ndarray:
        """d r_c / dq (2, nq)."""
        return self.at_q(q)[2]


def _c(value: float) -> sp.Float:
    """A parameter as an exact sympy float (no rational guessing)."""
    return sp.Float(float(value), 17)


def derive_fish(params: FishParams, env: str = 'water') -> SymbolicFish:
    """Derive the whole model of ``params`` in ``env`` ('water' or 'air-pivot', where the fluid
    is off as in the simulator) symbolically; see :class:`SymbolicFish`.

    Lagrange's equations by hand on plain symbols (q, qdot): p = dT/dqdot, M = dp/dqdot,
    F = Q + dT/dq - (dp/dq) qdot (sympy's LagrangesMethod gives the same equations, at
    about 40x the derivation time). Geometry, world frame, e(phi) = (cos phi, sin phi),
    n(phi) = (-sin phi, cos phi):
      p_1 = r_0 - (l_0 / 2) e(psi),  c_k = p_k - (l_k / 2) e(phi_k),
      p_{k+1} = p_k - l_k e(phi_k),  c_f = p_{n+1} - (l_f / 2) e(phi_f),
    velocities v = (dr/dq) qdot, body axes v_x = e . v, v_y = n . v; a force F at a point r
    adds (dr/dq)^T F to Q, a torque on body b adds it times dphi_b/dq.
    """
    water = env == 'water'
    body = params.body
    fl = params.fluid
    fin = params.fin
    fluid = water and fl.enabled
    segs = body.segments()
    n = len(segs) - 2
    nf = 1 if body.passive_fin else 0
    nbase = 3 if water else 1
    nq = nbase + n + nf
    qs = sp.symbols('qs0:%d' % nq)
    us = sp.symbols('us0:%d' % nq)
    tau = sp.symbols('tau0:%d' % n)
    qv = sp.Matrix(qs)
    uv = sp.Matrix(us)
    psi = qs[2] if water else qs[0]
    th = qs[nbase:]
    phi = [psi]
    for k in range(n):
        phi.append(phi[-1] + th[k])
    phi.append(phi[-1] + th[n] if nf else phi[-1])

    def e(a: sp.Expr) -> sp.Matrix:
        return sp.Matrix([sp.cos(a), sp.sin(a)])

    def nrm(a: sp.Expr) -> sp.Matrix:
        return sp.Matrix([-sp.sin(a), sp.cos(a)])
    mass = [_c(s.mass) for s in segs]
    length = [_c(s.length) for s in segs]
    mtot = sum(mass)

    def chain(r0: sp.Matrix) -> Tuple[list, list]:
        centres = [r0]
        joints = [r0 - length[0] / 2 * e(phi[0])]
        for b in range(1, n + 2):
            centres.append(joints[-1] - length[b] / 2 * e(phi[b]))
            if b <= n:
                joints.append(joints[-1] - length[b] * e(phi[b]))
        return centres, joints
    if water:
        r0 = sp.Matrix([qs[0], qs[1]])
        pivot_d = 0.0
    else:
        # The pivot sits at the straight body's centre of mass: d from the chain itself.
        cs, _ = chain(sp.zeros(2, 1))
        com_x = sum((m * c[0] for m, c in zip(mass, cs)), sp.S.Zero) / mtot
        pivot_d = -float(com_x.subs({qi: 0 for qi in qs}))
        r0 = _c(pivot_d) * e(psi)
    centres, joints = chain(r0)
    kin = sp.S.Zero
    gen = sp.zeros(nq, 1)

    def push(point: sp.Matrix, force: sp.Matrix) -> None:
        gen[:, 0] += point.jacobian(qv).T * force

    def twist(point: sp.Matrix, a: sp.Expr) -> Tuple[sp.Expr, sp.Expr]:
        v = point.jacobian(qv) * uv
        return (e(a).T * v)[0], (nrm(a).T * v)[0]
    omega = [(sp.Matrix([a]).jacobian(qv) * uv)[0] for a in phi]
    for b, seg in enumerate(segs):
        vx, vy = twist(centres[b], phi[b])
        om = omega[b]
        kin += mass[b] * (vx ** 2 + vy ** 2) / 2 + _c(seg.inertia) * om ** 2 / 2
        if fluid and fl.added_mass:
            lb = seg.length
            may = fl.k_lateral * fl.rho * math.pi * (0.5 * seg.height) ** 2 * lb
            max_ = 0.0 if b == n + 1 else fl.k_axial * seg.mass
            kin += (_c(max_) * vx ** 2 + _c(may) * vy ** 2
                    + _c(may * lb ** 2 / 12.0) * om ** 2) / 2
        if fluid and (b <= n or fl.fin_segment_drag):
            kx = _c(0.5 * fl.rho * fl.cd_axial * seg.s_axial)
            ky = _c(0.5 * fl.rho * fl.cf_lateral * seg.s_lateral)
            push(centres[b], -kx * vx * sp.Abs(vx) * e(phi[b])
                 - ky * vy * sp.Abs(vy) * nrm(phi[b]))
    if fluid and fin.area > 0.0:
        a = phi[-1]
        point = joints[-1] - _c(fin.force_point) * length[-1] * e(a)
        vx, vy = twist(point, a)
        speed = sp.sqrt(vx ** 2 + vy ** 2)
        alpha = sp.atan2(vy, vx)
        c_l = _c(fin.k_lift) * sp.sin(2 * alpha)
        c_d = _c(fin.c_d0) + _c(fin.k_drag) * (1 - sp.cos(2 * alpha))
        qdyn = _c(0.5 * fl.rho * fin.area) * speed ** 2
        # Fin axes: v_hat = (vx, vy) / U, z x v_hat = (-vy, vx) / U.
        lift = -qdyn * c_l * (-vy * e(a) + vx * nrm(a)) / speed
        drag = -qdyn * c_d * (vx * e(a) + vy * nrm(a)) / speed
        push(point, lift + drag)
    dphi = [sp.Matrix([a]).jacobian(qv).T for a in phi]
    for k in range(1, n + 1):
        gen[:, 0] += tau[k - 1] * (dphi[k] - dphi[k - 1])
    if nf:
        thf, thfd = th[n], us[-1]
        stop = _c(body.fin_stop)
        ks = _c(body.fin_k_stop)
        cs_ = _c(body.fin_c_stop)
        tau_f = (-_c(body.fin_stiffness) * thf - _c(body.fin_damping) * thfd
                 + sp.Piecewise((-ks * (thf - stop) - cs_ * thfd, thf > stop),
                                (-ks * (thf + stop) - cs_ * thfd, thf < -stop),
                                (0, True)))
        gen[:, 0] += tau_f * (dphi[n + 1] - dphi[n])
    if not water:
        pv = params.pivot
        kin += _c(pv.inertia) * us[0] ** 2 / 2
        gen[0, 0] += -_c(pv.damping) * us[0]
    mom = sp.Matrix([kin]).jacobian(uv).T
    mm = mom.jacobian(uv)
    dpq = mom.jacobian(qv)
    fo = gen + sp.Matrix([kin]).jacobian(qv).T - dpq * uv
    com = sum((m * c for m, c in zip(mass, centres)), sp.zeros(2, 1)) / mtot
    # Two functions (one common-subexpression pass each): of q, and of (q, qdot, tau).
    fns = {
        'q': sp.lambdify(list(qs), [mm, com, com.jacobian(qv)], 'numpy', cse=True),
        'qu': sp.lambdify(list(qs) + list(us) + list(tau), [fo, dpq[:nbase, :]], 'numpy',
                          cse=True),
    }
    return SymbolicFish(n, nf, water, pivot_d, fns)


def _em_law() -> Callable[..., Tuple[float, float, float]]:
    """The EM joint law of :mod:`tuna_sim.joints` for one joint, written symbolically:

      k_t = mode_k k0 (1 + k1 min(|theta|, theta_sat) / theta_ref) (1 - alpha_kt h dT)
      R = R_eq (1 + alpha_r h dT),  dT = T - T_amb,  h = 1 with coil heating, else 0
      di/dt = (V - R i - k_t thetadot) / L_eq, or -(|i| - i_lim) sign(i) / tau_cl while
              |i| > i_lim and the coil would charge further
      tau = k_t i - b thetadot - tau_c tanh(thetadot / w_c) + tau_off
            - [|theta| > theta_s] (k_s (|theta| - theta_s) sign(theta) + c_s thetadot)
      dT/dt = h speedup (i^2 R - dT / R_th) / C_th
    Returns f(theta, thetadot, i, V, T, *constants) -> (tau, di/dt, dT/dt)."""
    th, thd, i, volts, temp = sp.symbols('theta thetadot i V T')
    names = ('mode_k k0 k1 theta_ref theta_sat r_eq l_eq i_lim tau_cl b tau_c w_c tau_off '
             'theta_s k_s c_s heat t_amb a_r a_kt speedup c_th r_th')
    c = sp.symbols(names)
    (mode_k, k0, k1, th_ref, th_sat, r_eq, l_eq, i_lim, tau_cl, visc, coul, w_c, tau_off,
     th_s, k_s, c_s, heat, t_amb, a_r, a_kt, speedup, c_th, r_th) = c
    rise = heat * (temp - t_amb)
    kt = mode_k * k0 * (1 + k1 * sp.Min(sp.Abs(th), th_sat) / th_ref) * (1 - a_kt * rise)
    res = r_eq * (1 + a_r * rise)
    di = (volts - res * i - kt * thd) / l_eq
    di = sp.Piecewise((-(sp.Abs(i) - i_lim) * sp.sign(i) / tau_cl,
                       (sp.Abs(i) > i_lim) & (di * sp.sign(i) > 0)), (di, True))
    torque = (kt * i - visc * thd - coul * sp.tanh(thd / w_c) + tau_off
              - sp.Piecewise((k_s * (sp.Abs(th) - th_s) * sp.sign(th) + c_s * thd,
                              sp.Abs(th) > th_s), (0, True)))
    dtemp = heat * speedup * (i ** 2 * res - rise / r_th) / c_th
    return sp.lambdify([th, thd, i, volts, temp] + list(c), (torque, di, dtemp), 'math')


_EM_LAW: Optional[Callable[..., Tuple[float, float, float]]] = None


def em_joint(params: FishParams, mode: str, k: int, theta: float, thetadot: float,
             current: float, volts: float, temp: float) -> Tuple[float, float, float]:
    """(tau (N m), di/dt (A/s), dT/dt (K/s)) of joint k (0-based) in drive ``mode`` by the
    symbolic law of :func:`_em_law`, from the parameter classes alone."""
    global _EM_LAW
    if _EM_LAW is None:
        _EM_LAW = _em_law()
    p = params.joint
    d = params.disturbance

    def per(v: object) -> float:
        return float(v) if isinstance(v, (int, float)) else float(tuple(v)[k])
    r_eq, l_eq, mode_k, i_lim = p.mode_constants(mode)
    return _EM_LAW(theta, thetadot, current, volts, temp, mode_k, p.k0, p.k1, p.theta_ref,
                   p.theta_sat, r_eq, l_eq, i_lim, p.current_limit_tau,
                   p.viscous + per(d.extra_viscous), p.coulomb + per(d.extra_coulomb),
                   p.w_coulomb, per(d.offset_torque), p.theta_stop, p.k_stop, p.c_stop,
                   1.0 if d.heating else 0.0, d.ambient_temp, d.alpha_resistance,
                   d.alpha_kt, d.speedup, d.thermal_capacitance, d.thermal_resistance)


def state_derivative(fish: SymbolicFish, params: FishParams, y: np.ndarray, joints: str,
                     mode: str = 'cruise', volts: Optional[np.ndarray] = None,
                     prescribed: Optional[Tuple[np.ndarray, np.ndarray, np.ndarray]] = None,
                     scale: Optional[np.ndarray] = None) -> np.ndarray:
    """dy/dt of a :class:`~tuna_sim.simulator.FishSimulator` state y from the symbolic model.

    The layout is the simulator's: [base, (theta), {theta_f}, p_base, (thetadot),
    {thetadot_f}, (currents), (temperatures)], base = (x_c, y_c, psi) in water (the rigid
    centre of mass, heading) or (psi) on the pivot; () only with ``joints`` 'em', {} only
    with the passive fin. The state is decoded by its definitions alone: the head centre
    from r_c(q) = y[0:2], the base speeds from p = dT/dqdot_base, linear in qdot. Then
      EM joints:    M qddot = F(q, qdot, tau(EM law))
      ideal joints: theta, thetadot, thetaddot = ``prescribed`` (n,) each, and
                    M_FF qddot_F = F_F - M_FP thetaddot over the free coordinates F (the
                    base and theta_f) with tau = 0 (the prescribed joints' torques do no
                    work on F),
    and dy = (dr_c/dq qdot, psidot, thetadot, dp/dt = (dp/dq) qdot + (dp/dqdot) qddot,
    thetaddot, di/dt, dT/dt).

    ``scale`` (same size as dy), if given, receives the size of what each entry sums: for the
    momentum rates |dp/dq| |qdot| + |dp/dqdot| |qddot| (they can cancel to far less, e.g.
    the pivot's -c_p psidot), |dy| elsewhere: the yardstick of a round-off comparison.
    """
    n, nf, nb = fish.n, fish.nf, fish.nb
    ideal = joints == 'ideal'
    nr = nb + (0 if ideal else n) + nf
    nq = fish.nq
    q = np.zeros(nq)
    u = np.zeros(nq)
    if ideal:
        th, thd, thdd = (np.asarray(a, dtype=float) for a in prescribed)
        q[nb:nb + n] = th
        u[nb:nb + n] = thd
    else:
        q[nb:nb + n] = y[nb:nb + n]
        u[nb:nb + n] = y[nr + nb:nr + nb + n]
    if nf:
        q[-1] = y[nr - 1]
        u[-1] = y[2 * nr - 1]
    if fish.water:
        q[2] = y[2]
        q[0:2] = np.asarray(y[0:2]) - fish.com(q)       # r_c(q) = (x, y) + r_c(0, 0, ...)
        # (M and dr_c/dq do not depend on the head's position; evaluated again below.)
    else:
        q[0] = y[0]
    mm, com, com_jac = fish.at_q(q)
    dp_du = mm[:nb]                                      # p = dT/dqdot_base = M[base] qdot
    p = np.asarray(y[nr:nr + nb], dtype=float)
    u[:nb] = np.linalg.solve(dp_du[:, :nb], p - dp_du[:, nb:] @ u[nb:])
    tau = np.zeros(n)
    didt = np.zeros(n)
    dtemp = np.zeros(n)
    if not ideal:
        cur = y[2 * nr:2 * nr + n]
        temp = y[2 * nr + n:2 * nr + 2 * n]
        for k in range(n):
            tau[k], didt[k], dtemp[k] = em_joint(params, mode, k, q[nb + k], u[nb + k],
                                                 cur[k], volts[k], temp[k])
    fo, dp_dq = fish.at_qu(q, u, tau)
    if ideal:
        free = np.r_[0:nb, nb + n:nq]
        pres = np.arange(nb, nb + n)
        qdd = np.empty(nq)
        qdd[pres] = thdd
        qdd[free] = np.linalg.solve(mm[np.ix_(free, free)], fo[free] - mm[np.ix_(free, pres)]
                                    @ thdd)
    else:
        qdd = np.linalg.solve(mm, fo)
    dy = np.empty(2 * nr + (0 if ideal else 2 * n))
    if fish.water:
        dy[0:2] = com_jac @ u
        dy[2] = u[2]
    else:
        dy[0] = u[0]
    if not ideal:
        dy[nb:nb + n] = u[nb:nb + n]
        dy[nr + nb:nr + nb + n] = qdd[nb:nb + n]
        dy[2 * nr:2 * nr + n] = didt
        dy[2 * nr + n:] = dtemp
    if nf:
        dy[nr - 1] = u[-1]
        dy[2 * nr - 1] = qdd[-1]
    dy[nr:nr + nb] = dp_dq @ u + dp_du @ qdd
    if scale is not None:
        scale[:] = np.abs(dy)
        scale[nr:nr + nb] = np.abs(dp_dq) @ np.abs(u) + np.abs(dp_du) @ np.abs(qdd)
    return dy
