"""The CPG's equations, once: plain Python that numba compiles (:mod:`tuna_cpg.cpg`).

State s = (phi_1..n, r, r', x, x', f, f', lag, lag') (rad, rad/s, Hz):

  phi_i' = 2 pi f + c_i,   c_i = sum_{|i-j|=1} w (r_j + r0) sin(phi_j - phi_i - (i - j) lag)
  r_i''  = (a^2 / 4) (R_i - r_i) - a r_i'        (likewise x_i, f, lag with their targets)

:func:`coupling` (c_i) and :func:`deriv` are plain Python functions registered with numba
(``register_jitable``: compiled code calls them inlined); :func:`substeps` is the RK4 loop in
plain Python and :data:`rk4_substeps` the same function compiled (``cache=True``; without
numba, the plain function).
Both run the same arithmetic in the same order, so they give the same numbers bit for bit
(tested), and :meth:`tuna_cpg.cpg.Cpg.sample` calls the same :func:`coupling` for the phase
rate in theta'. Cost of each (bench/bench_cpg_paths.py): the node and the sweep compile.
"""

import math

import numpy as np

try:
    from numba import njit
    from numba.extending import register_jitable
    AVAILABLE = True
except ImportError:  # pragma: no cover - numba is in the pinned requirements
    AVAILABLE = False

    def register_jitable(fn):
        """Stand-in decorator: the function stays plain Python."""
        return fn

    def njit(*args, **kwargs):
        """Stand-in decorator: the function stays plain Python."""
        def wrap(fn):
            return fn
        return wrap


@register_jitable
def coupling(s, i, n, w, r0, lag):
    """c_i = sum_{j = i +- 1, 0 <= j < n} w (r_j + r0) sin(phi_j - phi_i - (i - j) lag)
    (rad/s) from the state s (any indexable: an array, or a list of floats)."""
    acc = 0.0
    for j in (i - 1, i + 1):
        if 0 <= j < n:
            acc += w * (s[n + j] + r0) * math.sin(s[j] - s[i] - (i - j) * lag)
    return acc


@register_jitable
def deriv(s, n, a, w, r0, tr, tx, tf, tlag, out):
    """out = ds/dt with the targets R = tr, X = tx, F = tf, Phi = tlag (module docstring)."""
    k = 0.25 * a * a
    f = s[5 * n]
    lag = s[5 * n + 2]
    for i in range(n):
        out[i] = 2.0 * math.pi * f + coupling(s, i, n, w, r0, lag)
        out[n + i] = s[2 * n + i]
        out[2 * n + i] = k * (tr[i] - s[n + i]) - a * s[2 * n + i]
        out[3 * n + i] = s[4 * n + i]
        out[4 * n + i] = k * (tx[i] - s[3 * n + i]) - a * s[4 * n + i]
    out[5 * n] = s[5 * n + 1]
    out[5 * n + 1] = k * (tf - f) - a * s[5 * n + 1]
    out[5 * n + 2] = s[5 * n + 3]
    out[5 * n + 3] = k * (tlag - lag) - a * s[5 * n + 3]


def substeps(s, n_sub, h, n, a, w, r0, tr, tx, tf, tlag):
    """``n_sub`` classic RK4 steps of size h (s) from state s (float64 array, not changed);
    returns the new state with the phases wrapped to [-pi, pi)."""
    m = s.size
    k1 = np.empty(m)
    k2 = np.empty(m)
    k3 = np.empty(m)
    k4 = np.empty(m)
    tmp = np.empty(m)
    x = s.copy()
    for _ in range(n_sub):
        deriv(x, n, a, w, r0, tr, tx, tf, tlag, k1)
        for q in range(m):
            tmp[q] = x[q] + 0.5 * h * k1[q]
        deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k2)
        for q in range(m):
            tmp[q] = x[q] + 0.5 * h * k2[q]
        deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k3)
        for q in range(m):
            tmp[q] = x[q] + h * k3[q]
        deriv(tmp, n, a, w, r0, tr, tx, tf, tlag, k4)
        for q in range(m):
            x[q] = x[q] + (h / 6.0) * (k1[q] + 2.0 * k2[q] + 2.0 * k3[q] + k4[q])
    # sin() in the coupling is 2 pi periodic, so the wrap changes nothing downstream.
    for i in range(n):
        x[i] = (x[i] + math.pi) % (2.0 * math.pi) - math.pi
    return x


# The compiled loop, also called from other compiled code (tuna_sim's batched sweep loop).
rk4_substeps = njit(cache=True, error_model='numpy')(substeps)

_warm = False


def warm_up() -> None:
    """Compile (or load from numba's cache) before the first real step, so that the first
    step of a node in a lockstep graph is not delayed by compilation."""
    global _warm
    if AVAILABLE and not _warm:
        z = np.zeros(1)
        rk4_substeps(np.zeros(9), 1, 1e-3, 1, 1.0, 1.0, 0.1, z, z, 0.0, 0.0)
        _warm = True
