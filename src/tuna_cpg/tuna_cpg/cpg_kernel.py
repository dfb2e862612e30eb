"""Compiled (numba) RK4 substeps of the CPG equations of :mod:`tuna_cpg.cpg`.

The same right-hand side as :meth:`tuna_cpg.cpg.Cpg._deriv`, written with scalar loops so that
numba compiles it; state s = (phi_1..n, r, r', x, x', f, f', lag, lag') (rad, rad/s, Hz):

  phi_i' = 2 pi f + sum_{|i-j|=1} w (r_j + r0) sin(phi_j - phi_i - (i - j) lag)
  r_i''  = (a^2 / 4) (R_i - r_i) - a r_i'        (likewise x_i, f, lag with their targets)

The numpy path stays the reference (and the fallback without numba): a test checks that both
agree to 1e-12. A per-step numpy call costs microseconds on a 19-element state, which made the
CPG most of the cost of an electromagnetic-joint sweep cell; compiled, it is negligible.
"""

import math

import numpy as np

try:
    from numba import njit
    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is in the pinned requirements
    AVAILABLE = False

    def njit(*args, **kwargs):
        def wrap(fn):
            return fn
        return wrap


@njit(cache=True, error_model='numpy')
def _deriv(s, n, a, w, r0, tr, tx, tf, tlag, out):
    k = 0.25 * a * a
    f = s[5 * n]
    lag = s[5 * n + 2]
    for i in range(n):
        acc = 0.0
        for j in (i - 1, i + 1):
            if 0 <= j < n:
                acc += w * (s[n + j] + r0) * math.sin(s[j] - s[i] - (i - j) * lag)
        out[i] = 2.0 * math.pi * f + acc
        out[n + i] = s[2 * n + i]
        out[2 * n + i] = k * (tr[i] - s[n + i]) - a * s[2 * n + i]
        out[3 * n + i] = s[4 * n + i]
        out[4 * n + i] = k * (tx[i] - s[3 * n + i]) - a * s[4 * n + i]
    out[5 * n] = s[5 * n + 1]
    out[5 * n + 1] = k * (tf - f) - a * s[5 * n + 1]
    out[5 * n + 2] = s[5 * n + 3]
    out[5 * n + 3] = k * (tlag - lag) - a * s[5 * n + 3]


@njit(cache=True, error_model='numpy')
def rk4_substeps(s, n_sub, h, n, a, w, r0, tr, tx, tf, tlag):
    """``n_sub`` classic RK4 steps of size h (s) from state s; returns the new state with
    the phases wrapped to [-pi, pi)."""
    m = s.size
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    tmp = np.empty(m)
    x = s.copy()
    for _ in range(n_sub):
        _deriv(x, n, a, w, r0, tr, tx, tf, tlag, k1)
        for q in range(m):
            tmp[q] = x[q] + 0.5 * h * k1[q]
        _deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k2)
        for q in range(m):
            tmp[q] = x[q] + 0.5 * h * k2[q]
        _deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k3)
        for q in range(m):
            tmp[q] = x[q] + h * k3[q]
        _deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k4)
        for q in range(m):
            x[q] = x[q] + (h / 6.0) * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
    # Phases wrapped to [-pi, pi) as Cpg.step does on its numpy path (same float modulo).
    for i in range(n):
        x[i] = (x[i] + math.pi) % (2.0 * math.pi) - math.pi
    return x


_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) before the first real step, so that the first
    step of a node in a lockstep graph is not delayed by compilation."""
    global _warm
    if AVAILABLE and not _warm:
        z = np.zeros(1)
        rk4_substeps(np.zeros(9), 1, 1e-3, 1, 1.0, 1.0, 0.1, z, z, 0.0, 0.0)
        _warm = True
