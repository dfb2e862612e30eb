"""Compiled (numba) kernel of the simulator's equations: the same model as :mod:`model`,
:mod:`joints` and :class:`~tuna_sim.simulator.FishSimulator`, fused into one RK4 loop.

Equations (see :mod:`model` for the derivation, :mod:`simulator` for the state layout):

* kinematics: phi_b = psi + sum_{k <= b} theta_k; joints p_{k+1} = p_k - l_k e(phi_k);
  centres c_b = p_b - (l_b / 2) e(phi_b); body-frame partial velocities J_b (3 x nq);
* Kane form M(q) udot = Q(q, u, tau), M = sum_b J_b^T diag(m + m_ax, m + m_ay, I + I_a) J_b,
  Q = tau_gen + sum_b J_b^T (W_b - M_b Jdot_b u - g_b) (fluid drag, fin lift/drag, Kirchhoff
  added-mass coupling);
* momentum form of the base: water, state (x_com, y_com, psi, p_b); pivot, state (psi, p_psi)
  with u = B u_r; dp_b/dt = Q_ext,b (minus the pivot damping);
* EM joints: L_eq di/dt = V - R_eq(T) i - k_t(theta, T) thetadot (current limiter as in
  :mod:`joints`), tau = k_t i - b thetadot - tau_c tanh(thetadot / w_c) + tau_off + tau_stop,
  coil temperature C_th dT/dt = speedup (i^2 R_eq(T) - (T - T_amb) / R_th);
* ideal joints: theta, thetadot prescribed at every RK4 stage time (t, t + h/2, t + h);
* passive caudal fin joint (S[_NF] = 1): one more hinge coordinate theta_f = q[n + 3] about
  p_{n+1} (nj = n + 1 hinges, nq = nj + 3), torque tau_f = -k_f theta_f - c_f thetadot_f
  + tau_stop,f on it; free in both joint modes (ideal: the partitioned system
  M_FF udot_F = Q_F - M_FP thetaddot over F = (base, theta_f));
* fixed-step classical RK4 with step h (s), inputs held over the call.

Small symmetric positive-definite systems are solved by an in-place Cholesky factorisation.
All arrays are float64; the packing of the parameters is done by :class:`KernelModel`.
If numba is not installed, :data:`AVAILABLE` is False and the simulator keeps its numpy path.
"""

import math
from typing import Tuple

import numpy as np

try:  # pragma: no cover - depends on the environment
    from numba import njit, prange
    AVAILABLE = True
except ImportError:  # pragma: no cover
    AVAILABLE = False

    def njit(*args, **kwargs):
        """Stand-in decorator: leaves the function as plain Python."""
        if args and callable(args[0]):
            return args[0]
        return lambda f: f

    prange = range

# error_model 'numpy': a float division by zero gives inf / nan as on the numpy path instead
# of a check before every division (the kernel runs ~25 % faster; results are unchanged).
_JIT = dict(cache=True, error_model='numpy')

# Rows of the body table BT (nb columns).
_MASS, _MX, _MY, _MI, _AX, _AY, _KX, _KY, _STEP, _HALF = range(10)
# Entries of the scalar table S.
(_FIN_ON, _FIN_GAIN, _FIN_OX, _K_LIFT, _C_D0, _K_DRAG, _MTOT, _PIV_D, _PIV_DAMP,
 _PIV_I, _NF, _FJ_K, _FJ_C, _FJ_STOP, _FJ_KSTOP, _FJ_CSTOP) = range(16)
_N_SC = 16
# Entries of the EM table E.
(_R_EQ, _L_EQ, _MODE_K, _I_LIM, _K0, _K1, _TH_REF, _TH_SAT, _WCOUL, _TH_STOP, _K_STOP,
 _C_STOP, _CL_TAU, _HEAT, _T_AMB, _C_TH, _R_TH, _A_R, _A_KT, _SPEEDUP) = range(20)
# Rows of the per-joint table JT (n columns).
_VISC, _COUL, _TOFF = range(3)
# Rows of the scratch vector table WS (each of length max(3 nb, nq)).
(_W_Q, _W_U, _W_C, _W_S, _W_PVX, _W_PVY, _W_RX, _W_RY, _W_TAU, _W_DIDT, _W_DTEMP, _W_F,
 _W_QEXT, _W_VX, _W_VY, _W_W, _W_G, _W_EXT, _W_RHS, _W_UB, _W_B0, _W_FM, _W_FR,
 _W_X, _W_PT) = range(25)
_N_WS = 25


@njit(**_JIT)
def workspace(n):
    """Scratch arrays of one derivative evaluation: (WS, jr, M, 3x3, reduced system), sized
    for the passive fin (n + 4 coordinates); the rigid chain uses the leading n + 3."""
    nb = n + 2
    nq = n + 4
    return (np.zeros((_N_WS, 3 * nb)), np.zeros((3 * nb, nq)), np.zeros((nq, nq)),
            np.zeros((3, 3)), np.zeros((nq, nq)))


@njit(**_JIT)
def _n_hinges(n, sc):
    """Hinge coordinates nj: n actuated joints, plus the passive fin's theta_f."""
    return n + 1 if sc[_NF] > 0.0 else n


@njit(**_JIT)
def _fin_torque(th, thd, sc):
    """Passive fin joint torque (N m): -k theta - c thetadot, plus the stop beyond theta_s."""
    t = -sc[_FJ_K] * th - sc[_FJ_C] * thd
    pen = abs(th) - sc[_FJ_STOP]
    if pen > 0.0:
        sg = 1.0 if th > 0.0 else -1.0
        t -= sc[_FJ_KSTOP] * pen * sg + sc[_FJ_CSTOP] * thd
    return t


@njit(**_JIT)
def _kinematics(q, n, nj, bt, jr, ws):
    """Fill jr (3 nb, nq) with the body-frame partial velocities, ws rows C, S with
    cos/sin phi_b and RX, RY with the body centres (nj hinges: n, or n + 1 with the
    passive fin, whose angle then adds to the last link's)."""
    nb = n + 2
    nq = nj + 3
    c = ws[_W_C]
    s = ws[_W_S]
    ang = q[2]
    for b in range(nb):
        if 1 <= b <= nj:
            ang += q[2 + b]
        c[b] = math.cos(ang)
        s[b] = math.sin(ang)
    # Pivots: 0 = head centre, k = joint p_k; centres r_b.
    pvx = ws[_W_PVX]
    pvy = ws[_W_PVY]
    rx = ws[_W_RX]
    ry = ws[_W_RY]
    pvx[0] = q[0]
    pvy[0] = q[1]
    rx[0] = q[0]
    ry[0] = q[1]
    px = q[0]
    py = q[1]
    for k in range(n + 1):
        px -= bt[_STEP, k] * c[k]
        py -= bt[_STEP, k] * s[k]
        if k + 1 < nb:
            pvx[k + 1] = px
            pvy[k + 1] = py
        rx[k + 1] = px - bt[_HALF, k] * c[k + 1]
        ry[k + 1] = py - bt[_HALF, k] * s[k + 1]
    for i in range(3 * nb):
        for j in range(nq):
            jr[i, j] = 0.0
    for b in range(nb):
        cb = c[b]
        sb = s[b]
        i0 = 3 * b
        jr[i0, 0] = cb
        jr[i0, 1] = sb
        jr[i0 + 1, 0] = -sb
        jr[i0 + 1, 1] = cb
        kmax = b if b < nj else nj
        for k in range(kmax + 1):
            dx = rx[b] - pvx[k]
            dy = ry[b] - pvy[k]
            jr[i0, 2 + k] = -cb * dy + sb * dx
            jr[i0 + 1, 2 + k] = sb * dy + cb * dx
            jr[i0 + 2, 2 + k] = 1.0


@njit(**_JIT)
def _mass_matrix(n, nj, bt, jr, mm):
    """mm = sum_b J_b^T diag(mx, my, mi) J_b."""
    nb = n + 2
    nq = nj + 3
    for i in range(nq):
        for j in range(nq):
            mm[i, j] = 0.0
    for b in range(nb):
        # Body b moves with the base and hinges 1..min(b, nj) only.
        ncol = 3 + (b if b < nj else nj)
        i0 = 3 * b
        mx = bt[_MX, b]
        my = bt[_MY, b]
        mi = bt[_MI, b]
        for i in range(ncol):
            ax = mx * jr[i0, i]
            ay = my * jr[i0 + 1, i]
            az = mi * jr[i0 + 2, i]
            for j in range(i, ncol):
                mm[i, j] += ax * jr[i0, j] + ay * jr[i0 + 1, j] + az * jr[i0 + 2, j]
    for i in range(nq):
        for j in range(i):
            mm[i, j] = mm[j, i]


@njit(**_JIT)
def _forces(n, nj, bt, sc, jr, u, tau, force, qext, ws):
    """Q (nq) and Q_ext on the base (3) as in ChainModel.forces (no user wrench); tau (nj)
    holds the hinge torques (the passive fin's last). The body-frame twists are left in ws
    rows VX, VY, W."""
    nb = n + 2
    nq = nj + 3
    c = ws[_W_C]
    s = ws[_W_S]
    vx = ws[_W_VX]
    vy = ws[_W_VY]
    w = ws[_W_W]
    for b in range(nb):
        a0 = 0.0
        a1 = 0.0
        a2 = 0.0
        i0 = 3 * b
        for j in range(nq):
            a0 += jr[i0, j] * u[j]
            a1 += jr[i0 + 1, j] * u[j]
            a2 += jr[i0 + 2, j] * u[j]
        vx[b] = a0
        vy[b] = a1
        w[b] = a2
    g = ws[_W_G]
    ext = ws[_W_EXT]
    cax = 0.0
    cay = 0.0
    for b in range(nb):
        if b == 0:
            ax = 0.0
            ay = 0.0
        else:
            k = b - 1
            st = w[k] * w[k] * bt[_STEP, k]
            cax += st * c[k]
            cay += st * s[k]
            hw = bt[_HALF, k] * w[b] * w[b]
            ax = cax + hw * c[b]
            ay = cay + hw * s[b]
        axb = c[b] * ax + s[b] * ay + w[b] * vy[b]
        ayb = -s[b] * ax + c[b] * ay - w[b] * vx[b]
        ext[3 * b] = -bt[_KX, b] * vx[b] * abs(vx[b])
        ext[3 * b + 1] = -bt[_KY, b] * vy[b] * abs(vy[b])
        ext[3 * b + 2] = 0.0
        if b == nb - 1 and sc[_FIN_ON] > 0.0:
            fvx = vx[b]
            fvy = vy[b] + w[b] * sc[_FIN_OX]
            u2 = fvx * fvx + fvy * fvy
            if u2 > 0.0:
                sp = math.sqrt(u2)
                s2 = 2.0 * fvx * fvy / u2
                c2 = (fvx * fvx - fvy * fvy) / u2
                cl = sc[_K_LIFT] * s2
                cd = sc[_C_D0] + sc[_K_DRAG] * (1.0 - c2)
                kk = sc[_FIN_GAIN] * sp
                fx = kk * (cl * fvy - cd * fvx)
                fy = kk * (-cl * fvx - cd * fvy)
                ext[3 * b] += fx
                ext[3 * b + 1] += fy
                ext[3 * b + 2] += sc[_FIN_OX] * fy
        g[3 * b] = ext[3 * b] - (bt[_MX, b] * axb - w[b] * bt[_MY, b] * vy[b])
        g[3 * b + 1] = ext[3 * b + 1] - (bt[_MY, b] * ayb + w[b] * bt[_MX, b] * vx[b])
        g[3 * b + 2] = ext[3 * b + 2] - (bt[_AY, b] - bt[_AX, b]) * vx[b] * vy[b]
    for j in range(nq):
        acc = 0.0
        for i in range(3 * nb):
            acc += jr[i, j] * g[i]
        force[j] = acc
    for j in range(nj):
        force[3 + j] += tau[j]
    for j in range(3):
        acc = 0.0
        for i in range(3 * nb):
            acc += jr[i, j] * ext[i]
        qext[j] = acc


@njit(**_JIT)
def _solve_spd(a, b, m, x):
    """Solve a[:m, :m] x = b[:m] (a symmetric positive definite; a is overwritten)."""
    for j in range(m):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, m):
            acc = a[i, j]
            for k in range(j):
                acc -= a[i, k] * a[j, k]
            a[i, j] = acc / d
    for i in range(m):
        acc = b[i]
        for k in range(i):
            acc -= a[i, k] * x[k]
        x[i] = acc / a[i, i]
    for i in range(m - 1, -1, -1):
        acc = x[i]
        for k in range(i + 1, m):
            acc -= a[k, i] * x[k]
        x[i] = acc / a[i, i]


@njit(**_JIT)
def _em_joints(n, q, u, cur, temp, volts, em, jt, tau, didt, dtemp):
    """EM electrics/mechanics of the n joints (tau N m, di/dt A/s, dT/dt K/s); returns the
    electrical input power sum_j (L di/dt + R i + k_e thetadot) i (W)."""
    power = 0.0
    for j in range(n):
        th = q[3 + j]
        thd = u[3 + j]
        i = cur[j]
        a = min(abs(th), em[_TH_SAT])
        kt = em[_MODE_K] * em[_K0] * (1.0 + em[_K1] * a / em[_TH_REF])
        r = em[_R_EQ]
        rise = 0.0
        if em[_HEAT] > 0.0:
            rise = temp[j] - em[_T_AMB]
            kt *= 1.0 - em[_A_KT] * rise
            r *= 1.0 + em[_A_R] * rise
        di = (volts[j] - r * i - kt * thd) / em[_L_EQ]
        over = abs(i) - em[_I_LIM]
        if over > 0.0:
            sg = 1.0 if i > 0.0 else -1.0
            if di * sg > 0.0:
                di = -over * sg / em[_CL_TAU]
        t = (kt * i - jt[_VISC, j] * thd - jt[_COUL, j] * math.tanh(thd / em[_WCOUL])
             + jt[_TOFF, j])
        pen = abs(th) - em[_TH_STOP]
        if pen > 0.0:
            sg = 1.0 if th > 0.0 else (-1.0 if th < 0.0 else 0.0)
            t -= em[_K_STOP] * pen * sg + em[_C_STOP] * thd
        tau[j] = t
        didt[j] = di
        power += (em[_L_EQ] * di + r * i + kt * thd) * i
        if em[_HEAT] > 0.0:
            dtemp[j] = em[_SPEEDUP] * (i * i * r - rise / em[_R_TH]) / em[_C_TH]
        else:
            dtemp[j] = 0.0
    return power


@njit(**_JIT)
def _full(y, n, water, ideal, bt, sc, th_p, thd_p, q, u, jr, mm, ws, a):
    """Full q, u (and jr, M at q) from the reduced state; returns psidot."""
    nj = _n_hinges(n, sc)
    nb_ = 3 if water else 1
    nr = nb_ + (0 if ideal else n) + (nj - n)
    for j in range(n):
        if ideal:
            q[3 + j] = th_p[j]
            u[3 + j] = thd_p[j]
        else:
            q[3 + j] = y[nb_ + j]
            u[3 + j] = y[nr + nb_ + j]
    if nj > n:
        # Passive fin: the last free coordinate and speed of the state.
        q[3 + n] = y[nr - 1]
        u[3 + n] = y[2 * nr - 1]
    if water:
        q[0] = 0.0
        q[1] = 0.0
        q[2] = y[2]
        _kinematics(q, n, nj, bt, jr, ws)
        _mass_matrix(n, nj, bt, jr, mm)
        rx = ws[_W_RX]
        ry = ws[_W_RY]
        ox = 0.0
        oy = 0.0
        for b in range(n + 2):
            ox += bt[_MASS, b] * rx[b]
            oy += bt[_MASS, b] * ry[b]
        q[0] = y[0] - ox / sc[_MTOT]
        q[1] = y[1] - oy / sc[_MTOT]
        rhs = ws[_W_RHS]
        for i in range(3):
            acc = y[nr + i]
            for j in range(nj):
                acc -= mm[i, 3 + j] * u[3 + j]
            rhs[i] = acc
            for j in range(3):
                a[i, j] = mm[i, j]
        ub = ws[_W_UB]
        _solve_spd(a, rhs, 3, ub)
        u[0] = ub[0]
        u[1] = ub[1]
        u[2] = ub[2]
        return ub[2]
    d = sc[_PIV_D]
    psi = y[0]
    cp = math.cos(psi)
    sp = math.sin(psi)
    q[0] = d * cp
    q[1] = d * sp
    q[2] = psi
    _kinematics(q, n, nj, bt, jr, ws)
    _mass_matrix(n, nj, bt, jr, mm)
    b0 = ws[_W_B0]
    b0[0] = -d * sp
    b0[1] = d * cp
    b0[2] = 1.0
    row0 = 0.0
    for i in range(3):
        for j in range(3):
            row0 += b0[i] * mm[i, j] * b0[j]
    pw = y[nr]
    for j in range(nj):
        mb = 0.0
        for i in range(3):
            mb += b0[i] * mm[i, 3 + j]
        pw -= mb * u[3 + j]
    w = pw / (row0 + sc[_PIV_I])
    u[0] = -d * sp * w
    u[1] = d * cp * w
    u[2] = w
    return w


@njit(**_JIT)
def _solve_partitioned(a, f, nb_, n, thdd, scratch, rhs, x):
    """Ideal joints with the passive fin: solve a[F, F] x = f[F] - a[F, P] thetaddot over the
    free reduced coordinates F = (base 0..nb_-1, fin nb_ + n), P = the n joints nb_.. ."""
    m = nb_ + 1
    for i in range(m):
        ia = i if i < nb_ else nb_ + n
        acc = f[ia]
        for j in range(n):
            acc -= a[ia, nb_ + j] * thdd[j]
        rhs[i] = acc
        for k in range(m):
            scratch[i, k] = a[ia, k if k < nb_ else nb_ + n]
    _solve_spd(scratch, rhs, m, x)


@njit(**_JIT)
def _deriv(y, n, water, ideal, bt, sc, em, jt, volts, th_p, thd_p, thdd_p, dy, work):
    """dy/dt of the simulator state (layout of FishSimulator); work from :func:`workspace`."""
    nj = _n_hinges(n, sc)
    nf = nj - n
    nq = nj + 3
    nb = n + 2
    nb_ = 3 if water else 1
    nr = nb_ + (0 if ideal else n) + nf
    ws, jr, mm, a3, mr = work
    q = ws[_W_Q]
    u = ws[_W_U]
    w = _full(y, n, water, ideal, bt, sc, th_p, thd_p, q, u, jr, mm, ws, a3)
    tau = ws[_W_TAU]
    didt = ws[_W_DIDT]
    dtemp = ws[_W_DTEMP]
    for j in range(n):
        tau[j] = 0.0
    ws[_W_PT, 0] = 0.0
    if not ideal:
        ws[_W_PT, 0] = _em_joints(n, q, u, y[2 * nr:2 * nr + n], y[2 * nr + n:], volts, em,
                                  jt, tau, didt, dtemp)
    if nf:
        tau[n] = _fin_torque(q[3 + n], u[3 + n], sc)
    force = ws[_W_F]
    qext = ws[_W_QEXT]
    _forces(n, nj, bt, sc, jr, u, tau, force, qext, ws)
    c = ws[_W_C]
    s = ws[_W_S]
    vx = ws[_W_VX]
    vy = ws[_W_VY]
    # Base coordinate rates and momentum rates.
    if water:
        cvx = 0.0
        cvy = 0.0
        for b in range(nb):
            cvx += bt[_MASS, b] * (c[b] * vx[b] - s[b] * vy[b])
            cvy += bt[_MASS, b] * (s[b] * vx[b] + c[b] * vy[b])
        dy[0] = cvx / sc[_MTOT]
        dy[1] = cvy / sc[_MTOT]
        dy[2] = u[2]
        # dp/dt = Q + dT/dq_b: dT/dpsi = -(v_head x P)_z (FishSimulator._pdot).
        dy[nr] = qext[0]
        dy[nr + 1] = qext[1]
        dy[nr + 2] = qext[2] - (u[0] * y[nr + 1] - u[1] * y[nr])
    else:
        d = sc[_PIV_D]
        cp = math.cos(q[2])
        sp = math.sin(q[2])
        dy[0] = w
        dy[nr] = -d * sp * qext[0] + d * cp * qext[1] + qext[2] - sc[_PIV_DAMP] * w
    if ideal and not nf:
        return
    if not ideal:
        for j in range(n):
            dy[nb_ + j] = u[3 + j]
            dy[2 * nr + j] = didt[j]
            dy[2 * nr + n + j] = dtemp[j]
    if nf:
        dy[nr - 1] = u[3 + n]
    x = ws[_W_X]
    if water:
        if ideal:
            _solve_partitioned(mm, force, 3, n, thdd_p, mr, ws[_W_RHS], x)
            dy[nr + 3] = x[3]
            return
        _solve_spd(mm, force, nq, x)
        for j in range(nj):
            dy[nr + 3 + j] = x[3 + j]
        return
    # Pivot: reduced system B^T M B udot_r = B^T (Q - M Bdot u_r), Bdot u_r = -d w^2 e(psi).
    d = sc[_PIV_D]
    cp = math.cos(q[2])
    sp = math.sin(q[2])
    bdu0 = -d * cp * w * w
    bdu1 = -d * sp * w * w
    fm = ws[_W_FM]
    for i in range(nq):
        fm[i] = force[i] - mm[i, 0] * bdu0 - mm[i, 1] * bdu1
    b0 = ws[_W_B0]
    b0[0] = -d * sp
    b0[1] = d * cp
    b0[2] = 1.0
    m = nj + 1
    fr = ws[_W_FR]
    mr[0, 0] = sc[_PIV_I]
    fr[0] = -sc[_PIV_DAMP] * w
    for i in range(3):
        fr[0] += b0[i] * fm[i]
        for k in range(3):
            mr[0, 0] += b0[i] * mm[i, k] * b0[k]
    for j in range(nj):
        acc = 0.0
        for i in range(3):
            acc += b0[i] * mm[i, 3 + j]
        mr[0, 1 + j] = acc
        mr[1 + j, 0] = acc
        fr[1 + j] = fm[3 + j]
        for k in range(nj):
            mr[1 + j, 1 + k] = mm[3 + j, 3 + k]
    if ideal:
        # M is no longer needed: it is the scratch of the partitioned solve.
        _solve_partitioned(mr, fr, 1, n, thdd_p, mm, ws[_W_RHS], x)
        dy[nr + 1] = x[1]
        return
    _solve_spd(mr, fr, m, x)
    for j in range(nj):
        dy[nr + 1 + j] = x[1 + j]


@njit(**_JIT)
def integrate(y, nsteps, h, n, water, ideal, bt, sc, em, jt, volts, presc, energy):
    """``nsteps`` RK4 steps of size h (s) from y; returns the new state (y is not changed).

    presc (2 nsteps + 1, 3, n): ideal joints' (theta, thetadot, thetaddot) at the times
    t0 + j h / 2; ignored (may be (1, 3, n)) for EM joints. energy[0] += the electrical
    input energy over the call (J), by the RK4 quadrature h/6 (P1 + 2 P2 + 2 P3 + P4).
    """
    size = y.shape[0]
    yc = y.copy()
    rk4_into(yc, nsteps, h, n, water, ideal, bt, sc, em, jt, volts, presc, energy,
             np.empty(size), np.empty(size), np.empty(size), np.empty(size), np.empty(size),
             workspace(n))
    return yc


@njit(**_JIT)
def rk4_into(yc, nsteps, h, n, water, ideal, bt, sc, em, jt, volts, presc, energy, k1, k2,
             k3, k4, yt, work):
    """:func:`integrate` in place on yc, with the caller's scratch (k1..k4, yt of the state's
    size; work from :func:`workspace`): compiled loops that take many short steps
    (tuna_sim.compiled_loop) allocate them once."""
    size = yc.shape[0]
    for k in range(nsteps):
        i0 = 2 * k if ideal else 0
        i1 = 2 * k + 1 if ideal else 0
        i2 = 2 * k + 2 if ideal else 0
        _deriv(yc, n, water, ideal, bt, sc, em, jt, volts, presc[i0, 0], presc[i0, 1],
               presc[i0, 2], k1, work)
        p1 = work[0][_W_PT, 0]
        for i in range(size):
            yt[i] = yc[i] + 0.5 * h * k1[i]
        _deriv(yt, n, water, ideal, bt, sc, em, jt, volts, presc[i1, 0], presc[i1, 1],
               presc[i1, 2], k2, work)
        p2 = work[0][_W_PT, 0]
        for i in range(size):
            yt[i] = yc[i] + 0.5 * h * k2[i]
        _deriv(yt, n, water, ideal, bt, sc, em, jt, volts, presc[i1, 0], presc[i1, 1],
               presc[i1, 2], k3, work)
        p3 = work[0][_W_PT, 0]
        for i in range(size):
            yt[i] = yc[i] + h * k3[i]
        _deriv(yt, n, water, ideal, bt, sc, em, jt, volts, presc[i2, 0], presc[i2, 1],
               presc[i2, 2], k4, work)
        energy[0] += (h / 6.0) * (p1 + 2.0 * (p2 + p3) + work[0][_W_PT, 0])
        for i in range(size):
            yc[i] += (h / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


@njit(**_JIT)
def integrate_command(y, n1, n2, h, n, water, bt, sc, em1, jt1, v1, em2, jt2, v2, presc,
                      energy):
    """One control period of EM joints in one call: n1 steps with the joint tables and
    voltages (em1, jt1, v1) still held from the previous command (its latency), then n2
    steps with (em2, jt2, v2); as two :func:`integrate` calls."""
    y1 = integrate(y, n1, h, n, water, False, bt, sc, em1, jt1, v1, presc, energy)
    return integrate(y1, n2, h, n, water, False, bt, sc, em2, jt2, v2, presc, energy)


def _command_batch(ys, n1, n2, h, n, water, bt, sc, em1, jt1, v1, em2, jt2, v2, presc,
                   energy, obs):
    """One control period of many cells (rows of ys, (cells, size)): for each cell c
    :func:`integrate_command` with its own tables (em1[c], jt1[c], v1[c] held for n1 steps,
    then em2[c], jt2[c], v2[c] for n2), energy[c] (1,) accumulated, then :func:`observe` of
    the new state into obs[c] (10,). Returns the new states (ys is not changed). The same
    per-fish functions as the single-cell path, so each cell's result is the same bit for
    bit; ``prange`` spreads the cells over numba's threads in :data:`command_batch_parallel`.
    """
    cells = ys.shape[0]
    out = np.empty_like(ys)
    dummy = np.zeros((1, 3, n))
    for c in prange(cells):
        y = integrate_command(ys[c], n1, n2, h, n, water, bt, sc, em1[c], jt1[c], v1[c],
                              em2[c], jt2[c], v2[c], presc, energy[c])
        out[c] = y
        obs[c] = observe(y, n, water, False, bt, sc, dummy[0, 0], dummy[0, 1])
    return out


def _ideal_batch(ys, steps, m, h, n, water, bt, sc, em, jt, presc, energy, obs, fin, nr,
                 passive):
    """A whole ideal-joint run of many cells in one call: cell c's prescription presc[c]
    (2 steps m + 1, 3, n) at every RK4 stage time; per control period (m steps of h s) one
    :func:`integrate` and one :func:`observe` into obs[c, k] (and the passive fin's angle
    y[nr - 1] into fin[c, k]); returns the final states. As the single-cell loop of the sweep
    (tuna_sim.sweep._ideal_kernel_loop), bit for bit."""
    cells = ys.shape[0]
    out = np.empty_like(ys)
    volts = np.zeros(n)
    for c in prange(cells):
        y = ys[c].copy()
        for k in range(steps):
            a = 2 * k * m
            y = integrate(y, m, h, n, water, True, bt, sc, em, jt, volts,
                          presc[c, a:a + 2 * m + 1], energy[c])
            e = a + 2 * m
            obs[c, k] = observe(y, n, water, True, bt, sc, presc[c, e, 0], presc[c, e, 1])
            if passive:
                fin[c, k] = y[nr - 1]
        out[c] = y
    return out


# One source, two compilations: serial (one thread) and over numba's thread pool.
command_batch = njit(**_JIT)(_command_batch)
command_batch_parallel = njit(parallel=True, **_JIT)(_command_batch)
ideal_batch = njit(**_JIT)(_ideal_batch)
ideal_batch_parallel = njit(parallel=True, **_JIT)(_ideal_batch)


@njit(**_JIT)
def deriv(y, n, water, ideal, bt, sc, em, jt, volts, th_p, thd_p, thdd_p):
    """dy/dt (for tests against the numpy simulator)."""
    dy = np.empty(y.shape[0])
    _deriv(y, n, water, ideal, bt, sc, em, jt, volts, th_p, thd_p, thdd_p, dy, workspace(n))
    return dy


@njit(**_JIT)
def full_state(y, n, water, ideal, bt, sc, th_p, thd_p):
    """Full generalised coordinates q and speeds u of a state."""
    nq = _n_hinges(n, sc) + 3
    q = np.empty(nq)
    u = np.empty(nq)
    ws, jr, mm, a3, mr = workspace(n)
    _full(y, n, water, ideal, bt, sc, th_p, thd_p, q, u, jr, mm, ws, a3)
    return q, u


@njit(**_JIT)
def observe(y, n, water, ideal, bt, sc, th_p, thd_p):
    """Snapshot (10,): CoM x, y; head x, y, psi; head tip x, y; fin tip x, y; head speed
    along its heading (m, rad, m/s), world frame."""
    nq = _n_hinges(n, sc) + 3
    out = np.empty(10)
    observe_into(y, n, water, ideal, bt, sc, th_p, thd_p, np.empty(nq), np.empty(nq),
                 workspace(n), out)
    return out


@njit(**_JIT)
def observe_into(y, n, water, ideal, bt, sc, th_p, thd_p, q, u, work, out):
    """:func:`observe` into out (10,), with the caller's scratch q, u (n + 4) and work."""
    nb = n + 2
    ws, jr, mm, a3, mr = work
    _full(y, n, water, ideal, bt, sc, th_p, thd_p, q, u, jr, mm, ws, a3)
    c = ws[_W_C]
    s = ws[_W_S]
    # _kinematics ran with the head at the origin in water: shift by the head position.
    hx = q[0]
    hy = q[1]
    ox = 0.0
    oy = 0.0
    for b in range(nb):
        ox += bt[_MASS, b] * ws[_W_RX, b]
        oy += bt[_MASS, b] * ws[_W_RY, b]
    shx = hx - ws[_W_RX, 0]
    shy = hy - ws[_W_RY, 0]
    out[0] = ox / sc[_MTOT] + shx
    out[1] = oy / sc[_MTOT] + shy
    out[2] = hx
    out[3] = hy
    out[4] = q[2]
    out[5] = hx + bt[_STEP, 0] * c[0]
    out[6] = hy + bt[_STEP, 0] * s[0]
    # Fin tip: end of the fin, half its length behind the fin centre.
    lf = 2.0 * bt[_HALF, n]
    out[7] = ws[_W_RX, nb - 1] + shx - 0.5 * lf * c[nb - 1]
    out[8] = ws[_W_RY, nb - 1] + shy - 0.5 * lf * s[nb - 1]
    out[9] = c[0] * u[0] + s[0] * u[1]


@njit(**_JIT)
def chain_dynamics(q, u, tau, n, bt, sc):
    """M(q) (nq, nq), Q(q, u, tau) (nq) and Q_ext on the base (3), as ChainModel; tau (n)
    are the actuated joint torques (the passive fin's is added here)."""
    nj = _n_hinges(n, sc)
    nq = nj + 3
    ws, jr, mm, a3, mr = workspace(n)
    _kinematics(q, n, nj, bt, jr, ws)
    _mass_matrix(n, nj, bt, jr, mm)
    tj = ws[_W_TAU]
    for j in range(n):
        tj[j] = tau[j]
    if nj > n:
        tj[n] = _fin_torque(q[3 + n], u[3 + n], sc)
    force = np.empty(nq)
    qext = np.empty(3)
    _forces(n, nj, bt, sc, jr, u, tj, force, qext, ws)
    return mm[:nq, :nq].copy(), force, qext


def pack_model(model, pivot_d: float = 0.0, pivot_damping: float = 0.0,
               pivot_inertia: float = 0.0) -> Tuple[np.ndarray, np.ndarray]:
    """Body table BT (10, nb) and scalar table S (16,) of a :class:`ChainModel`."""
    nb = model.nb
    bt = np.zeros((10, nb))
    bt[_MASS] = model.mass
    bt[_MX] = model.mx
    bt[_MY] = model.my
    bt[_MI] = model.mi
    bt[_AX] = model.added_x
    bt[_AY] = model.added_y
    bt[_KX] = model.kx
    bt[_KY] = model.ky
    bt[_STEP, :model.n + 1] = model.step_len
    bt[_HALF, :model.n + 1] = model.half
    fp = model.params.fin
    sc = np.zeros(_N_SC)
    sc[_FIN_ON] = 1.0 if model.fin_on else 0.0
    sc[_FIN_GAIN] = model.fin_gain
    sc[_FIN_OX] = model.fin_ox
    sc[_K_LIFT] = fp.k_lift
    sc[_C_D0] = fp.c_d0
    sc[_K_DRAG] = fp.k_drag
    sc[_MTOT] = model.total_mass
    sc[_PIV_D] = pivot_d
    sc[_PIV_DAMP] = pivot_damping
    sc[_PIV_I] = pivot_inertia
    sc[_NF] = 1.0 if model.passive_fin else 0.0
    sc[_FJ_K] = model.fin_k
    sc[_FJ_C] = model.fin_c
    sc[_FJ_STOP] = model.fin_stop
    sc[_FJ_KSTOP] = model.fin_k_stop
    sc[_FJ_CSTOP] = model.fin_c_stop
    return bt, sc


def pack_joints(em_joints) -> Tuple[np.ndarray, np.ndarray]:
    """EM table E (20,) and per-joint table JT (3, n) of an :class:`EMJoints` (current mode
    and disturbances)."""
    p = em_joints.p
    d = em_joints.d
    em = np.zeros(20)
    em[_R_EQ] = em_joints.r_eq
    em[_L_EQ] = em_joints.l_eq
    em[_MODE_K] = em_joints.mode_k
    em[_I_LIM] = em_joints.i_lim
    em[_K0] = p.k0
    em[_K1] = p.k1
    em[_TH_REF] = p.theta_ref
    em[_TH_SAT] = p.theta_sat
    em[_WCOUL] = p.w_coulomb
    em[_TH_STOP] = p.theta_stop
    em[_K_STOP] = p.k_stop
    em[_C_STOP] = p.c_stop
    em[_CL_TAU] = p.current_limit_tau
    em[_HEAT] = 1.0 if d.heating else 0.0
    em[_T_AMB] = d.ambient_temp
    em[_C_TH] = d.thermal_capacitance
    em[_R_TH] = d.thermal_resistance
    em[_A_R] = d.alpha_resistance
    em[_A_KT] = d.alpha_kt
    em[_SPEEDUP] = d.speedup
    jt = np.zeros((3, em_joints.n))
    jt[_VISC] = em_joints.viscous
    jt[_COUL] = em_joints.coulomb
    jt[_TOFF] = em_joints.tau_offset
    return em, jt
