"""The sweep's EM closed loop compiled into the batched kernel: CPG, gait corrector, joint
controllers, Hall model and physics of many cells in one numba loop (prange over cells).

The loop restates, as scalar numba code, what the graph's Python cores do on the sweep's
closed loop (``SweepConfig(joints='em', controller_mode='closed_loop')``), step for step and
in the same floating-point order:

* tuna_cpg.pipeline.GaitPipeline.step: the CPG advanced dt = 1 / control_rate by
  :func:`tuna_cpg.cpg_kernel.rk4_substeps` (the same compiled RK4; substeps as
  Cpg._n_substeps) and sampled as Cpg.sample; swing estimates stamped t_e applied once
  t_e + estimate_delay_s <= t (SwingCorrector.add_estimate), then SwingCorrector.update
  (damped Newton step dr = K J^-1 (v(z) - v(y)), Broyden J += (Dy - J Dr) Dr^T / |Dr|^2)
  and .smooth, and the references corrected (SwingCorrector.corrected);
* per joint tuna_joint_control.controller.JointControllerCore.update in mode closed_loop,
  swing_loop 'gait', estimator 'fast' (FastSwingEstimator over one period): the velocity
  filter, the phase-locked least squares y = c0 + cs sin(phi) + cc cos(phi) once per
  reference period, the offset PID (back calculation), the correction smoother, the
  closed-loop servo reference, the PD servo V = Kp (theta_r - theta) + Kd (thetadot_r -
  thetadot_f) + feed-forwards, the resume ramp and the bus clamp;
* the Hall model theta_m = res * round((theta + sigma n) / res) on the noise n the cell's own
  generator draws (drawn beforehand, in the same order);
* the physics: :func:`fastmodel.integrate_command` (the command latency) and
  :func:`fastmodel.observe`, the simulator kernel's own functions.

The first control step (t = 0, where the cores reset and take their commands) runs in
Python through the cell's :class:`~tuna_sim.stack.ControlStack`; the cores' state after it is
read into arrays and the rest of the run is compiled. test_compiled_loop.py pins the compiled
runs against the Python stack's. :func:`supported` refuses every other configuration (open
loop, the paper estimator, windows of several periods, a schedule, ...): those run in
:mod:`tuna_sim.batch` on the Python cores.
"""

import math
from typing import Dict, List, Sequence, Tuple

import numpy as np

from . import fastmodel
from .fastmodel import njit, prange

# The CPG's own compiled RK4 and coupling term (one implementation: tuna_cpg.cpg_kernel);
# without them supported() is False and nothing here is compiled.
try:
    from tuna_cpg.cpg_kernel import coupling as _cpg_coupling
    from tuna_cpg.cpg_kernel import rk4_substeps as _cpg_rk4
except ImportError:  # pragma: no cover - a tuna_cpg without them
    _cpg_coupling = _cpg_rk4 = None

_JIT = dict(cache=True, error_model='numpy')

# Scalar parameters of a cell (P[c]).
(_A, _W, _R0, _LAM, _TRMAX, _MAXSUB, _TF, _TLAG, _GAIN, _SETTLE, _MAXC, _SMOOTH, _MINUPD,
 _GAP, _KP, _KD, _FFV, _FFO, _FFA, _VBUS, _VTAU, _CSMOOTH, _RAMP, _JLIM, _MINAMP, _PKP,
 _PTI, _PLO, _PHI, _PTT, _EMINAMP, _EMINS, _EGAP, _SIMVBUS, _RES, _SIGMA, _PERIODS,
 _MINDET) = range(38)
_N_P = 38
# Corrector scalars (CS[c]).
_F, _TCH, _HAS_LAST, _UPD = range(4)
# Per-joint controller state (CJ[c, j]).
(_TPREV, _MEAST, _MEASA, _VEL, _RESUME, _CX, _SA, _SX, _SQ, _CA, _CQ, _LASTEST,
 _HAS_LASTEST, _PI) = range(14)
_N_J = 14
# Estimator cycles (EC[c, j, 0 current | 1 closed]): m (9), b (3), count, t_first, t_last,
# u_first, u_last, progress; estimator scalars (ES[c, j]): has_closed, t_last, phase_last,
# has_t_last, unwrapped.
_CNT, _T0, _T1, _U0, _U1, _PROG = range(12, 18)
_N_CY = 18
_HAS_CLOSED, _ETLAST, _EPHLAST, _HAS_ETLAST, _UNWR = range(5)
# Per-joint corrector state (QJ[c, j]).
(_C_RE, _C_IM, _CS_RE, _CS_IM, _Z_RE, _Z_IM, _EST_T, _EST_RE, _EST_IM, _HAS_EST, _PREVT,
 _HAS_PREVT, _INT, _HAS_INT, _NOM) = range(15)
_N_Q = 15
_QUEUE = 64


def supported(cfg) -> bool:
    """Whether :func:`simulate_batch` compiles cfg's loop."""
    from tuna_cpg import cpg_kernel
    return (fastmodel.AVAILABLE and cpg_kernel.AVAILABLE and _cpg_coupling is not None
            and cfg.joints == 'em'
            and cfg.controller_mode == 'closed_loop' and cfg.estimator == 'fast')


@njit(**_JIT)
def _wrap(a):
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(**_JIT)
def _prior(f, cpf, cpr, cpi, i):
    """P_i(f), the corrector's correction prior (np.interp of both parts; 0 without one)."""
    if cpf.size == 0:
        return 0.0, 0.0
    return np.interp(f, cpf, cpr[:, i]), np.interp(f, cpf, cpi[:, i])


@njit(**_JIT)
def _cycle_add(cy, t, y, s, c, u):
    """_CycleSums.add."""
    cy[9] += y
    cy[10] += y * s
    cy[11] += y * c
    ss = s * s
    sc = s * c
    cc = c * c
    cy[0] += 1.0
    cy[1] += s
    cy[2] += c
    cy[3] += s
    cy[4] += ss
    cy[5] += sc
    cy[6] += c
    cy[7] += sc
    cy[8] += cc
    if cy[_CNT] == 0.0:
        cy[_T0] = t
        cy[_U0] = u
    cy[_T1] = t
    cy[_U1] = u
    cy[_CNT] += 1.0


@njit(**_JIT)
def _cycle_clear(cy):
    for q in range(_N_CY):
        cy[q] = 0.0
    cy[_T0] = np.nan
    cy[_T1] = np.nan
    cy[_U0] = np.nan
    cy[_U1] = np.nan


@njit(**_JIT)
def _estimate(p, cy):
    """FastSwingEstimator._estimate over the closed cycle: (amplitude, offset, phase, valid)."""
    enough = cy[_CNT] >= p[_EMINS] * p[_PERIODS] and cy[_T1] > cy[_T0]
    if not enough:
        return 0.0, np.nan, np.nan, False
    m = np.zeros((3, 3))
    b = np.zeros(3)
    for i in range(3):
        b[i] = 0.0 + cy[9 + i]
        for j in range(3):
            m[i, j] = 0.0 + cy[3 * i + j]
    if not np.all(np.isfinite(m)):
        return 0.0, np.nan, np.nan, False   # numpy's cond is NaN there: no solve
    if not np.linalg.cond(m) < 1e8:
        return 0.0, np.nan, np.nan, False
    coef = np.linalg.solve(m, b)
    amp = math.hypot(coef[1], coef[2])
    return amp, coef[0], math.atan2(coef[2], coef[1]), amp >= p[_EMINAMP]


@njit(**_JIT)
def _add_sample(p, ec, es, t, angle, ref_phase):
    """FastSwingEstimator.add_sample (one period per window); returns (new, amplitude,
    offset, phase, valid)."""
    cur = ec[0]
    if es[_HAS_ETLAST] > 0.0:
        step = _wrap(ref_phase - es[_EPHLAST])
        if t - es[_ETLAST] > p[_EGAP] or step < -0.5:
            es[_HAS_CLOSED] = 0.0
            _cycle_clear(cur)
        else:
            cur[_PROG] += step
            es[_UNWR] += step
    es[_ETLAST] = t
    es[_EPHLAST] = ref_phase
    es[_HAS_ETLAST] = 1.0
    _cycle_add(cur, t, angle, math.sin(ref_phase), math.cos(ref_phase), es[_UNWR])
    if cur[_PROG] < 2.0 * math.pi:
        return False, 0.0, 0.0, 0.0, False
    excess = cur[_PROG] - 2.0 * math.pi
    for q in range(_N_CY):
        ec[1, q] = cur[q]
    es[_HAS_CLOSED] = 1.0
    _cycle_clear(cur)
    cur[_PROG] = excess
    amp, off, ph, valid = _estimate(p, ec[1])
    return True, amp, off, ph, valid


@njit(**_JIT)
def _corrector_add(p, cs, qj, n, t, j, amp, ph, valid):
    """SwingCorrector.add_estimate(j + 1, t, amp, ph, valid)."""
    if not math.isfinite(t):
        return
    if qj[j, _HAS_PREVT] > 0.0 and t == qj[j, _PREVT]:
        return
    has_int = qj[j, _HAS_PREVT] > 0.0
    interval = t - qj[j, _PREVT] if has_int else 0.0
    k = p[_GAP]
    f = cs[_F]
    gap = (has_int and f > 0.0 and qj[j, _HAS_INT] > 0.0
           and interval > max(k / f, k * qj[j, _INT]))
    qj[j, _PREVT] = t
    qj[j, _HAS_PREVT] = 1.0
    if has_int and not gap:
        qj[j, _INT] = interval
        qj[j, _HAS_INT] = 1.0
    usable = valid and math.isfinite(amp) and math.isfinite(ph)
    if gap or (not usable and cs[_UPD] > 0.0):
        for i in range(n):
            qj[i, _HAS_EST] = 0.0
        cs[_HAS_LAST] = 0.0
        cs[_TCH] = t
    if not usable:
        return
    qj[j, _EST_T] = t
    qj[j, _EST_RE] = amp * math.cos(ph)
    qj[j, _EST_IM] = amp * math.sin(ph)
    qj[j, _HAS_EST] = 1.0


@njit(**_JIT)
def _corrector_update(p, cs, qj, jac, last_r, last_y, cpf, cpr, cpi, n, t):
    """SwingCorrector.update(t)."""
    f = cs[_F]
    if f <= 0.0 or p[_GAIN] <= 0.0:
        return
    period = 1.0 / f
    start = cs[_TCH] + p[_SETTLE] * period + 3.0 * p[_SMOOTH]
    for i in range(n):
        if qj[i, _HAS_EST] == 0.0 or qj[i, _EST_T] - period < start - 1e-9:
            return
    m = 2 * n
    y = np.empty(m)
    r = np.empty(m)
    pr = np.empty(m)
    for i in range(n):
        y[2 * i] = qj[i, _EST_RE]
        y[2 * i + 1] = qj[i, _EST_IM]
        re, im = _prior(f, cpf, cpr, cpi, i)
        x = qj[i, _Z_RE] / qj[i, _NOM]
        pr[2 * i] = re * x
        pr[2 * i + 1] = im * x
        r[2 * i] = qj[i, _Z_RE] + (pr[2 * i] + qj[i, _C_RE])
        r[2 * i + 1] = qj[i, _Z_IM] + (pr[2 * i + 1] + qj[i, _C_IM])
    if cs[_HAS_LAST] > 0.0:
        dr = r - last_r
        dy = y - last_y
        norm2 = np.dot(dr, dr)
        if norm2 >= p[_MINUPD] ** 2:
            theta = 1.0   # SwingCorrector's safeguard (swing_corrector._secant_weight)
            if p[_MINDET] > 0.0:
                tau = np.dot(dr, np.linalg.solve(jac, dy)) / norm2
                if tau < p[_MINDET]:
                    theta = (1.0 - p[_MINDET]) / (1.0 - tau)
            jac[:, :] = jac + theta * np.outer(dy - np.dot(jac, dr), dr) / norm2
    last_r[:] = r
    last_y[:] = y
    cs[_HAS_LAST] = 1.0
    err = np.empty(m)
    for i in range(n):
        err[2 * i] = qj[i, _Z_RE] - y[2 * i]
        err[2 * i + 1] = qj[i, _Z_IM] - y[2 * i + 1]
    step = np.linalg.solve(jac, err)
    lim = p[_MAXC]
    for i in range(n):
        g_re = p[_GAIN] * step[2 * i]
        g_im = p[_GAIN] * step[2 * i + 1]
        c_re = (pr[2 * i] + qj[i, _C_RE]) + g_re
        c_im = (pr[2 * i + 1] + qj[i, _C_IM]) + g_im
        mag = math.hypot(c_re, c_im)
        scale = lim / max(mag, 1e-300) if mag > lim else 1.0
        qj[i, _C_RE] = c_re * scale - pr[2 * i]
        qj[i, _C_IM] = c_im * scale - pr[2 * i + 1]
    cs[_TCH] = t
    cs[_UPD] += 1.0


@njit(**_JIT)
def _cell(p, cpf, cpr, cpi, s, tr, tx, cs, qj, jac, last_r, last_y, cj, ec, es, queue, nq,
          noise, y, v_prev, energy, ksim, k0, steps, period_ns, delay_ns, n1, n2, h, n, water, bt,
          sc, em, jt, nb, nr, passive, t_out, obs, theta, fin, en, current, volts):
    """Control steps k0 .. steps - 1 of one cell (state arrays updated in place). Returns -1,
    or the step at which a reading or reference was not finite: the Python cores then go
    stale (0 V), which this loop does not do, so the caller must not use the run."""
    dummy = np.zeros(n)
    angles = np.empty(n)
    ref_a = np.empty(n)
    ref_v = np.empty(n)
    ref_f = np.empty(n)
    ref_r = np.empty(n)
    ref_x = np.empty(n)
    ref_phi = np.empty(n)
    v_new = np.empty(n)
    presc = np.zeros((1, 3, n))
    size = y.shape[0]
    k1 = np.empty(size)
    k2 = np.empty(size)
    k3 = np.empty(size)
    k4 = np.empty(size)
    yt = np.empty(size)
    work = fastmodel.workspace(n)
    qo = np.empty(n + 4)
    uo = np.empty(n + 4)
    res = p[_RES]
    sigma = p[_SIGMA]
    dt_c = period_ns * 1e-9
    for k in range(k0, steps):
        t_ns = k * period_ns
        # Hall readings of the state at t_k.
        for j in range(n):
            angles[j] = res * np.rint((y[nb + j] + sigma * noise[k - k0, j]) / res)
            if not math.isfinite(angles[j]):
                return k
        # --- gait pipeline: CPG step, due estimates, corrector update and smoothing.
        r_max = p[_TRMAX]
        ra = 0.0
        for i in range(n):
            a_i = abs(s[n + i])
            if i == 0 or a_i > ra:
                ra = a_i
        if ra > r_max:
            r_max = ra
        rate = max(p[_A], p[_LAM] * p[_W] * (r_max + p[_R0]))
        hs = min(p[_MAXSUB], 0.5 / rate)
        n_sub = max(1, int(math.ceil(dt_c / hs - 1e-9)))
        s[:] = _cpg_rk4(s, n_sub, dt_c / n_sub, n, p[_A], p[_W], p[_R0], tr, tx, p[_TF],
                        p[_TLAG])
        f = s[5 * n]
        lag = s[5 * n + 2]
        for i in range(n):
            phi = s[i]
            r = s[n + i]
            rd = s[2 * n + i]
            x = s[3 * n + i]
            xd = s[4 * n + i]
            phid = 2.0 * math.pi * f + _cpg_coupling(s, i, n, p[_W], p[_R0], lag)
            sin_p = math.sin(phi)
            cos_p = math.cos(phi)
            ref_a[i] = x + r * sin_p
            ref_v[i] = xd + rd * sin_p + r * cos_p * phid
            ref_f[i] = f
            ref_r[i] = r
            ref_x[i] = x
            ref_phi[i] = phi
        # Estimates stamped at least the delay before t_k, in (stamp, joint) order.
        used = 0
        for e in range(nq[0]):
            if queue[e, 0] + delay_ns <= t_ns:
                _corrector_add(p, cs, qj, n, queue[e, 0] * 1e-9, int(queue[e, 1]),
                               queue[e, 2], queue[e, 3], queue[e, 4] > 0.0)
                used += 1
            else:
                break
        if used:
            for e in range(used, nq[0]):
                queue[e - used] = queue[e]
            nq[0] -= used
        _corrector_update(p, cs, qj, jac, last_r, last_y, cpf, cpr, cpi, n, t_ns * 1e-9)
        tau = p[_SMOOTH]
        kk = 1.0 if tau <= 0.0 else dt_c / (tau + dt_c)
        for i in range(n):
            qj[i, _CS_RE] = qj[i, _CS_RE] + kk * (qj[i, _C_RE] - qj[i, _CS_RE])
            qj[i, _CS_IM] = qj[i, _CS_IM] + kk * (qj[i, _C_IM] - qj[i, _CS_IM])
        for i in range(n):
            c_re = qj[i, _CS_RE]
            c_im = qj[i, _CS_IM]
            if cpf.size:
                pre, pim = _prior(ref_f[i], cpf, cpr, cpi, i)
                c_re = c_re + pre * ref_r[i] / qj[i, _NOM]
                c_im = c_im + pim * ref_r[i] / qj[i, _NOM]
            sn = math.sin(ref_phi[i])
            co = math.cos(ref_phi[i])
            w = 2.0 * math.pi * ref_f[i]
            ref_a[i] = ref_a[i] + c_re * sn + c_im * co
            ref_v[i] = ref_v[i] + w * (c_re * co - c_im * sn)
        for i in range(n):
            if not (math.isfinite(ref_a[i]) and math.isfinite(ref_v[i])
                    and math.isfinite(ref_f[i]) and math.isfinite(ref_r[i])
                    and math.isfinite(ref_x[i]) and math.isfinite(ref_phi[i])):
                return k
        # --- joint controllers.
        t = t_ns * 1e-9
        for j in range(n):
            c = cj[j]
            dt = t - c[_TPREV]
            c[_TPREV] = t
            a = angles[j]
            hh = t - c[_MEAST]
            raw = (a - c[_MEASA]) / hh
            c[_VEL] += hh / (p[_VTAU] + hh) * (raw - c[_VEL])
            c[_MEAST] = t
            c[_MEASA] = a
            new, e_amp, e_off, e_ph, e_valid = _add_sample(p, ec[j], es[j], t, a, ref_phi[j])
            if new:
                swinging = ref_r[j] >= p[_MINAMP]
                usable = e_valid or (not swinging and math.isfinite(e_off))
                if usable:
                    has_dt = c[_HAS_LASTEST] > 0.0
                    dt_est = t - c[_LASTEST] if has_dt else 0.0
                    c[_LASTEST] = t
                    c[_HAS_LASTEST] = 1.0
                    if not has_dt or dt_est <= 0.0:
                        dt_est = p[_PERIODS] / max(ref_f[j], 1e-3)
                    # Offset PID, derivative-free, back-calculation anti-windup.
                    err = ref_x[j] - e_off
                    pp = p[_PKP] * err
                    i_new = c[_PI] + (p[_PKP] / p[_PTI]) * err * dt_est
                    rawu = pp + i_new + 0.0
                    u = min(max(rawu, p[_PLO]), p[_PHI])
                    alpha = min(dt_est / p[_PTT], 1.0) if math.isfinite(p[_PTT]) else 0.0
                    i_new += alpha * (u - rawu)
                    c[_PI] = i_new
                    c[_CX] = u
                # The estimate goes to the pipeline stamped t_k (the stack's rule).
                q = nq[0]
                queue[q, 0] = t_ns
                queue[q, 1] = j
                queue[q, 2] = e_amp
                queue[q, 3] = e_ph
                queue[q, 4] = 1.0 if e_valid else 0.0
                nq[0] = q + 1
            tau = p[_CSMOOTH]
            kk = 1.0 if tau <= 0.0 else dt / (tau + dt)
            c[_SA] += kk * (c[_CA] - c[_SA])
            c[_SX] += kk * (c[_CX] - c[_SX])
            c[_SQ] += kk * (c[_CQ] - c[_SQ])
            lim = p[_JLIM]
            omega = 2.0 * math.pi * ref_f[j]
            sin_p = math.sin(ref_phi[j])
            cos_p = math.cos(ref_phi[j])
            theta_r = ref_a[j] + c[_SX] + c[_SA] * sin_p + c[_SQ] * cos_p
            vel_r = ref_v[j] + omega * (c[_SA] * cos_p - c[_SQ] * sin_p)
            if abs(theta_r) > lim:
                theta_r = math.copysign(lim, theta_r)
                vel_r = 0.0
            omega = 2.0 * math.pi * ref_f[j]
            centre = ref_x[j] + c[_SX]
            acc_r = -omega * omega * (theta_r - centre)
            vv = (p[_KP] * (theta_r - a) + p[_KD] * (vel_r - c[_VEL]) + p[_FFV] * vel_r
                  + p[_FFA] * acc_r + p[_FFO] * (ref_x[j] + c[_SX]))
            if p[_RAMP] > 0.0:
                vv *= min(1.0, (t - c[_RESUME]) / p[_RAMP])
            vv = min(max(vv, -p[_VBUS]), p[_VBUS])
            volts[k, j] = vv
            vb = p[_SIMVBUS]
            v_new[j] = min(max(vv, -vb), vb)
        # --- physics over [t_k, t_k+1]: the previous command for n1 steps, then this one.
        # As fastmodel.integrate_command, in place with this cell's scratch.
        fastmodel.rk4_into(y, n1, h, n, water, False, bt, sc, em, jt, v_prev, presc, energy,
                           k1, k2, k3, k4, yt, work)
        fastmodel.rk4_into(y, n2, h, n, water, False, bt, sc, em, jt, v_new, presc, energy,
                           k1, k2, k3, k4, yt, work)
        v_prev[:] = v_new
        ksim += n1 + n2
        t_out[k] = ksim * h
        fastmodel.observe_into(y, n, water, False, bt, sc, dummy, dummy, qo, uo, work, obs[k])
        for j in range(n):
            theta[k, j] = y[nb + j]
            current[k, j] = y[2 * nr + j]
        if passive:
            fin[k] = y[nr - 1]
        en[k] = energy[0]
    return -1


def _run_cells(p, cpf, cpr, cpi, s, tr, tx, cs, qj, jac, last_r, last_y, cj, ec, es, queue,
               nq, noise, y, v_prev, energy, ksim, k0, steps, period_ns, delay_ns, n1, n2, h,
               n, water, bt, sc, em, jt, nb, nr, passive, t_out, obs, theta, fin, en, current,
               volts, status):
    """:func:`_cell` for every cell (first axis of each array but the shared ones); its
    return value in status[c]."""
    for c in prange(y.shape[0]):
        status[c] = _cell(
            p[c], cpf, cpr, cpi, s[c], tr[c], tx[c], cs[c], qj[c], jac[c], last_r[c],
            last_y[c], cj[c], ec[c], es[c], queue[c], nq[c], noise[c], y[c], v_prev[c],
            energy[c], ksim, k0, steps, period_ns, delay_ns, n1, n2, h, n, water, bt, sc,
            em[c], jt[c], nb, nr, passive, t_out[c], obs[c], theta[c], fin[c], en[c],
            current[c], volts[c])


run_cells = njit(**_JIT)(_run_cells)
run_cells_parallel = njit(parallel=True, **_JIT)(_run_cells)


def _opt(x) -> Tuple[float, float]:
    return (0.0, 0.0) if x is None else (float(x), 1.0)


def _cell_state(cfg, sim, stack, period_ns: int) -> dict:
    """The cores' state after the first control step as arrays; ValueError if the loop is not
    the one compiled here."""
    pipe = stack.pipeline
    cpg = pipe.cpg
    cor = pipe.corrector
    n = sim.n
    why = []
    if not pipe.correct or len(pipe.schedule) or pipe.heading_mode != 'off':
        why.append('the pipeline runs more than the CPG and the gait corrector')
    from tuna_cpg import cpg_kernel
    if (pipe._period_ns != period_ns or pipe._estimates
            or getattr(cpg, '_substeps', None) is not cpg_kernel.rk4_substeps):
        why.append('the pipeline is not at the control rate or not compiled')
    for ctrl in stack.controllers:
        cc = ctrl.config
        g = ctrl._pid_x._gains
        if (cc.mode, cc.swing_loop, cc.estimator, cc.fast_periods) != (
                'closed_loop', 'gait', 'fast', 1) or ctrl._estimator.periods != 1:
            why.append('a controller is not closed_loop / gait / fast over one period')
        if g.td != 0.0 or g.anti_windup != 'back_calculation' or ctrl._stale \
                or ctrl._skip_estimates or ctrl.config != stack.controllers[0].config:
            why.append('a controller runs an offset PID or state not compiled here')
    if cor._f is None or cor._t_change is None or cor._last_r is not None:
        why.append('the corrector has no command')
    if why:
        raise ValueError('; '.join(sorted(set(why))))
    c0 = stack.controllers[0]
    cc = c0.config
    pid = c0._pid_x
    est = c0._estimator
    p = np.zeros(_N_P)
    vals = {_A: cpg._a, _W: cpg._w, _R0: cpg._r0, _LAM: cpg._lam_max,
            _TRMAX: cpg._target_r_max, _MAXSUB: cpg._config.max_substep_s,
            _TF: float(cpg._target_f), _TLAG: float(cpg._target_lag),
            _GAIN: cor.config.gain, _SETTLE: cor.config.settle_periods,
            _MAXC: cor.config.max_correction_rad, _SMOOTH: cor.config.smoothing_s,
            _MINUPD: cor.config.min_update_rad, _MINDET: cor.config.min_det_ratio,
            _GAP: cor.config.gap_periods,
            _KP: cc.servo.kp, _KD: cc.servo.kd, _FFV: cc.servo.ff_velocity,
            _FFO: cc.servo.ff_offset, _FFA: cc.servo.ff_accel, _VBUS: cc.bus_voltage,
            _VTAU: cc.velocity_filter_tau_s, _CSMOOTH: cc.correction_smoothing_s,
            _RAMP: cc.resume_ramp_s, _JLIM: cc.joint_limit_rad, _MINAMP: cc.min_amplitude_rad,
            _PKP: pid._gains.kp, _PTI: pid._gains.ti, _PLO: pid._gains.output_min,
            _PHI: pid._gains.output_max, _PTT: pid._tt, _EMINAMP: est.min_amplitude,
            _EMINS: est.min_samples_per_period, _EGAP: est.max_gap_s,
            _SIMVBUS: sim.em.p.v_bus, _RES: sim.sensors.res, _SIGMA: sim.sensors.p.hall_noise,
            _PERIODS: cc.fast_periods}
    for i, v in vals.items():
        p[i] = v
    cs = np.zeros(4)
    cs[_F], cs[_TCH], cs[_HAS_LAST], cs[_UPD] = cor._f, cor._t_change, 0.0, cor._updates
    qj = np.zeros((n, _N_Q))
    cj = np.zeros((n, _N_J))
    ec = np.zeros((n, 2, _N_CY))
    es = np.zeros((n, 5))
    for i in range(n):
        q = qj[i]
        q[_C_RE], q[_C_IM] = cor._c[i].real, cor._c[i].imag
        q[_CS_RE], q[_CS_IM] = cor._cs[i].real, cor._cs[i].imag
        q[_Z_RE], q[_Z_IM] = cor._z[i].real, cor._z[i].imag
        e = cor._est[i]
        if e is not None:
            q[_EST_T], q[_EST_RE], q[_EST_IM], q[_HAS_EST] = e.t, e.value.real, e.value.imag, 1
        q[_PREVT], q[_HAS_PREVT] = _opt(cor._prev_t[i])
        q[_INT], q[_HAS_INT] = _opt(cor._interval[i])
        q[_NOM] = cor._nominal[i]
        ctrl = stack.controllers[i]
        c = cj[i]
        c[_TPREV], c[_MEAST], c[_MEASA] = ctrl._t_prev, ctrl._meas_t, ctrl._meas_angle
        c[_VEL], c[_RESUME] = ctrl._velocity, ctrl._resume_t
        c[_CX], c[_SA], c[_SX], c[_SQ] = ctrl._c_x, ctrl._s_a, ctrl._s_x, ctrl._s_q
        c[_CA], c[_CQ] = ctrl._c_a, ctrl._c_q
        c[_LASTEST], c[_HAS_LASTEST] = _opt(ctrl._last_est_t)
        c[_PI] = ctrl._pid_x._i
        fe = ctrl._estimator
        for slot, cyc in [(0, fe._current)] + [(1, x) for x in fe._cycles]:
            ec[i, slot, :9] = cyc._m
            ec[i, slot, 9:12] = cyc._b
            ec[i, slot, 12:] = (cyc.count, cyc.t_first, cyc.t_last, cyc.u_first, cyc.u_last,
                                cyc.progress)
        es[i, _HAS_CLOSED] = float(len(fe._cycles))
        es[i, _ETLAST], es[i, _HAS_ETLAST] = _opt(fe._t_last)
        es[i, _EPHLAST] = 0.0 if fe._phase_last is None else fe._phase_last
        es[i, _UNWR] = fe._unwrapped
    return {'p': p, 's': cpg._s.copy(), 'tr': np.asarray(cpg._target_r, float).copy(),
            'tx': np.asarray(cpg._target_x, float).copy(), 'cs': cs, 'qj': qj,
            'jac': np.array(cor._jac, float), 'cj': cj, 'ec': ec, 'es': es,
            'cpf': np.asarray(cor._cprior_f, float),
            'cpr': np.ascontiguousarray(np.asarray(cor._cprior).real.reshape(-1, n)),
            'cpi': np.ascontiguousarray(np.asarray(cor._cprior).imag.reshape(-1, n)),
            'delay_ns': pipe._delay_ns}


def simulate_batch(cells: Sequence[Tuple[float, float]], cfg, parallel: bool = False
                   ) -> List[Dict[str, np.ndarray]]:
    """:func:`tuna_sim.sweep.simulate` of every (frequency Hz, phase lag pi) cell of cfg's
    closed loop, compiled (see the module docstring); ValueError if cfg's loop is not the
    one compiled here (:func:`supported`, and the cores' own state after the first step)."""
    from .sweep import _em_stack, cell_simulator
    if not supported(cfg):
        raise ValueError('not the compiled closed loop: EM joints, closed_loop, fast estimator')
    cells = [(float(f), float(lag)) for f, lag in cells]
    cn = len(cells)
    if cn == 0:
        return []
    period = 1.0 / cfg.control_rate
    steps = int(round(cfg.duration * cfg.control_rate))
    period_ns = int(round(1e9 / cfg.control_rate))
    sims = [cell_simulator(cfg) for _ in cells]
    sim0 = sims[0]
    if not sim0.uses_kernel:
        raise ValueError('the simulator is not on its kernel')
    n, nb, nr = sim0.n, sim0._nb, sim0._nr
    t = np.empty((cn, steps))
    obs = np.empty((cn, steps, 10))
    theta = np.empty((cn, steps, n))
    fin = np.zeros((cn, steps))
    en = np.empty((cn, steps))
    current = np.empty((cn, steps, n))
    volts = np.empty((cn, steps, n))
    states = []
    for c, ((f, lag), sim) in enumerate(zip(cells, sims)):
        stack = _em_stack(cfg, f, lag * math.pi, n)
        # The first step on the Python cores (simulate's loop body at k = 0).
        step = stack.control(0, sim.sensors.hall(sim.joint_angles()))
        sim.step_command(period, step.volts, step.drive_mode, cfg.command_delay)
        volts[c, 0] = step.volts
        t[c, 0] = sim.t
        obs[c, 0] = sim.observe()
        theta[c, 0] = sim.joint_angles()
        fin[c, 0] = sim.fin_angle()
        en[c, 0] = sim.electrical_energy()
        current[c, 0] = sim.currents()
        st = _cell_state(cfg, sim, stack, period_ns)
        st['noise'] = sim.sensors.rng_hall.standard_normal((max(steps - 1, 0), n))
        st['em'], st['jt'] = sim._kernel_joint_tables()
        st['y'] = sim._y.copy()
        st['v_prev'] = sim._volts.copy()
        st['energy'] = sim._energy.copy()
        states.append(st)
    n1, n2 = sim0._segment_steps(period, cfg.command_delay)

    def stacked(key):
        return np.ascontiguousarray(np.stack([st[key] for st in states]))

    first = states[0]
    for st in states[1:]:
        if not (np.array_equal(st['cpf'], first['cpf']) and st['delay_ns'] == first['delay_ns']
                and np.array_equal(st['cpr'], first['cpr'])
                and np.array_equal(st['cpi'], first['cpi'])):
            raise ValueError('the cells of a batch must share the corrector prior and delay')
    if steps > 1:
        queue = np.zeros((cn, _QUEUE, 5))
        nq = np.zeros((cn, 1), dtype=np.int64)
        kernel = run_cells_parallel if parallel else run_cells
        status = np.full(cn, -1, dtype=np.int64)
        kernel(stacked('p'), first['cpf'], first['cpr'], first['cpi'], stacked('s'),
               stacked('tr'), stacked('tx'), stacked('cs'), stacked('qj'), stacked('jac'),
               np.zeros((cn, 2 * n)), np.zeros((cn, 2 * n)), stacked('cj'), stacked('ec'),
               stacked('es'), queue, nq, stacked('noise'), stacked('y'), stacked('v_prev'),
               stacked('energy'), int(sim0._k), 1, steps, period_ns, int(first['delay_ns']),
               n1, n2, sim0.dt, n, nb == 3, sim0._k_bt, sim0._k_sc, stacked('em'),
               stacked('jt'), nb, nr, bool(sim0.passive_fin), t, obs, theta, fin, en,
               current, volts, status)
        bad = np.nonzero(status >= 0)[0]
        if bad.size:
            c = int(bad[0])
            raise ValueError('cell %r: a reading or reference is not finite at step %d (the '
                             'Python cores go stale there)' % (cells[c], int(status[c])))
    return [{'t': t[c], 'obs': obs[c], 'theta': theta[c], 'fin': fin[c], 'energy': en[c],
             'current': current[c], 'volts': volts[c], 'mass': np.array(sim.model.total_mass),
             'body_length': np.array(float(np.sum(sim.model.length)))}
            for c, sim in enumerate(sims)]
