"""Uncertainty of the calibrated parameters and of the predictions made with them (no ROS).

Parameter covariance from a least-squares fit's Jacobian (issue 16 item 5). For residuals
r(x) in R^m of p free parameters x, solved at x*, J = dr/dx (m, p) at x*:

    s^2   = r^T r / (m - p)                 residual variance (units of r, squared)
    C     = s^2 (J^T J)^-1                  covariance of x* (units of x_i x_j)

Assumptions: the residuals are independent, of one variance, the model is linear in x near
x* (over about one standard deviation), and x* is interior (not on a bound). When the
residuals are already divided by a known standard deviation (``sigma`` given, e.g. the
tolerance of a value read off a figure), C = (J^T J)^-1 with no s^2; this is also what a fit
with m = p (no degrees of freedom) allows. The interval of x_i at level 1 - alpha is
x*_i +- t_{1 - alpha/2, m - p} sqrt(C_ii) (Student's t; the normal quantile for a known
sigma).

Identifiability: the condition number of J^T J after each column of J is divided by its
norm (so it does not depend on the parameters' units): 1 for orthogonal effects, ~1e4 or
more when a combination of parameters leaves the residuals almost unchanged (that direction
is the eigenvector of the smallest eigenvalue). J^T J is inverted through the SVD of J; a
singular value below ``rcond`` times the largest is refused (the data do not determine the
parameters; hold one), never regularised silently.

Predictions: :func:`draw` gives n parameter vectors from N(x*, C) (seeded; antithetic pairs
x* +- L z so the draws' mean is x* and a response linear in x has its band centred on the
nominal; L is the symmetric square root of C from its eigen-decomposition, so a zero C gives
x* exactly). :func:`band` summarises a quantity over the draws: mean, standard deviation
(ddof 1) and the 5th / 95th percentiles (numpy's linear interpolation).
"""

from dataclasses import dataclass, replace
from typing import Callable, Dict, Mapping, Optional, Sequence, Tuple

import numpy as np
from scipy import stats


@dataclass(frozen=True)
class FitCovariance:
    """A fit's parameter covariance and what it rests on.

    cov (p, p): covariance of the parameters (their units squared); s2: residual variance
    used (1.0 for a known sigma); dof = m - p; singular: singular values of J with its
    columns scaled to unit norm; condition: cond(J^T J) of those scaled columns (= ratio of
    the extreme singular values, squared); weak: the unit eigenvector of the least
    determined combination of the (scaled) parameters.
    """

    cov: np.ndarray
    s2: float
    dof: int
    singular: np.ndarray
    condition: float
    weak: np.ndarray
    known_sigma: bool

    def std(self) -> np.ndarray:
        """Standard deviations of the parameters (sqrt of the diagonal of cov)."""
        return np.sqrt(np.diag(self.cov))

    def intervals(self, x: Sequence[float], level: float = 0.95
                  ) -> Tuple[np.ndarray, np.ndarray]:
        """(low, high) of x +- q sqrt(C_ii): q Student's t with dof degrees of freedom at
        (1 + level) / 2, or the normal quantile for a known sigma."""
        if not 0.0 < level < 1.0:
            raise ValueError(f'level must be in (0, 1), not {level}')
        p = (1.0 + level) / 2.0
        q = float(stats.norm.ppf(p) if self.known_sigma else stats.t.ppf(p, self.dof))
        x = np.asarray(x, float)
        return x - q * self.std(), x + q * self.std()


def fd_jacobian(fun: Callable[[np.ndarray], np.ndarray], x: Sequence[float],
                steps: Sequence[float]) -> Tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobian J_ij = (r_i(x + h_j e_j) - r_i(x - h_j e_j)) / (2 h_j)
    of ``fun`` at ``x`` with absolute steps ``steps`` (units of x); returns (J, r(x)).
    2 p + 1 evaluations."""
    x = np.asarray(x, float)
    h = np.asarray(steps, float)
    if h.shape != x.shape or np.any(~(h > 0.0)):
        raise ValueError('steps must be positive, one per parameter')
    r0 = np.asarray(fun(x), float)
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h[j]
        cols.append((np.asarray(fun(x + e), float) - np.asarray(fun(x - e), float))
                    / (2.0 * h[j]))
    return np.column_stack(cols), r0


def covariance(jac: np.ndarray, residuals: np.ndarray, sigma: Optional[float] = None,
               rcond: float = 1e-10) -> FitCovariance:
    """The covariance of a least-squares solution from its Jacobian ``jac`` (m, p) and
    residuals (m,) at the solution (module docstring). ``sigma`` None: s^2 from the
    residuals (needs m > p); a number: the residuals are taken as already divided by their
    known standard deviation (the value is the sigma they were divided by, only checked
    positive) and s^2 = 1."""
    J = np.atleast_2d(np.asarray(jac, float))
    r = np.asarray(residuals, float).ravel()
    m, p = J.shape
    if r.size != m:
        raise ValueError(f'{r.size} residuals for a Jacobian of {m} rows')
    if not np.all(np.isfinite(J)) or not np.all(np.isfinite(r)):
        raise ValueError('the Jacobian and residuals must be finite')
    dof = m - p
    if sigma is None:
        if dof <= 0:
            raise ValueError(f'{m} residuals for {p} parameters: no residual variance '
                             '(give the residuals\' known sigma)')
        s2 = float(r @ r) / dof
    else:
        if not sigma > 0.0:
            raise ValueError('sigma must be positive')
        s2 = 1.0
    norms = np.linalg.norm(J, axis=0)
    if np.any(norms == 0.0):
        raise ValueError('a parameter does not change any residual (a zero column of J): '
                         'the data do not determine it')
    u, sv, vt = np.linalg.svd(J, full_matrices=False)
    if sv[-1] <= rcond * sv[0]:
        raise ValueError('J^T J is singular to rcond %g (singular values %s): the data do '
                         'not determine the parameters' % (rcond, sv))
    cov = s2 * (vt.T / sv ** 2) @ vt
    scaled = np.linalg.svd(J / norms, compute_uv=True, full_matrices=False)
    ssv = scaled[1]
    return FitCovariance(cov=cov, s2=s2, dof=dof, singular=ssv,
                         condition=float((ssv[0] / ssv[-1]) ** 2), weak=scaled[2][-1],
                         known_sigma=sigma is not None)


def bootstrap_indices(m: int, n: int, seed: int = 0) -> np.ndarray:
    """n resamples (n, m) of the indices 0 .. m - 1 with replacement (a case bootstrap over
    m cells), numpy Generator(PCG64(seed)); a resample of fewer than two distinct cells is
    drawn again."""
    if m < 2 or n < 1:
        raise ValueError('a bootstrap needs m >= 2 cells and n >= 1 resamples')
    rng = np.random.Generator(np.random.PCG64(seed))
    out = []
    while len(out) < n:
        idx = rng.integers(0, m, m)
        if np.unique(idx).size >= 2:
            out.append(np.sort(idx))
    return np.array(out)


def sqrt_psd(cov: np.ndarray) -> np.ndarray:
    """Symmetric square root L (L L = C) of a positive semi-definite covariance; refuses a
    matrix that is not symmetric or has an eigenvalue below -1e-12 of its largest."""
    c = np.asarray(cov, float)
    square = c.ndim == 2 and c.shape[0] == c.shape[1]
    if not square or not np.allclose(c, c.T, rtol=1e-9, atol=0.0):
        raise ValueError('a covariance must be a symmetric square matrix')
    w, v = np.linalg.eigh(c)
    top = max(float(np.max(np.abs(w))), 0.0) if w.size else 0.0
    if np.any(w < -1e-12 * top):
        raise ValueError('the covariance is not positive semi-definite (eigenvalues %s)' % w)
    return (v * np.sqrt(np.clip(w, 0.0, None))) @ v.T


def draw(mean: Sequence[float], cov: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """n draws (n, p) from N(mean, cov): antithetic pairs mean + L z, mean - L z of a
    numpy Generator(PCG64(seed)) (the last draw unpaired when n is odd); the same seed,
    the same draws."""
    if n < 1:
        raise ValueError('n must be at least 1')
    mu = np.asarray(mean, float)
    L = sqrt_psd(cov)
    if L.shape != (mu.size, mu.size):
        raise ValueError('mean and covariance sizes differ')
    rng = np.random.Generator(np.random.PCG64(seed))
    z = rng.standard_normal(((n + 1) // 2, mu.size))
    d = z @ L
    out = np.empty((n, mu.size))
    out[0::2] = mu + d[:(n + 1) // 2]
    out[1::2] = mu - d[:n // 2]
    return out


def band(values: Sequence[float]) -> Dict[str, float]:
    """mean, std (ddof 1; 0 for one value), p5, p95 (linear interpolation) of ``values``;
    NaN where a value is NaN (e.g. a tank trial in air)."""
    v = np.asarray(values, float)
    if v.size == 0:
        raise ValueError('no values')
    if np.any(np.isnan(v)):
        return {'mean': float('nan'), 'std': float('nan'), 'p5': float('nan'),
                'p95': float('nan')}
    return {'mean': float(np.mean(v)), 'std': float(np.std(v, ddof=1)) if v.size > 1 else 0.0,
            'p5': float(np.percentile(v, 5.0)), 'p95': float(np.percentile(v, 95.0))}


# -- parameters of tuna_sim.params.FishParams by name ('group.field') ---------------------

def get_value(params: object, name: str) -> float:
    """The value of ``name`` ('fluid.cd_axial', 'joint.k0', ...) of a FishParams."""
    group, attr = name.split('.')
    return float(getattr(getattr(params, group), attr))


def with_values(params: object, values: Mapping[str, float]) -> object:
    """Copy of a FishParams with the named fields ('group.field': value) set."""
    groups: Dict[str, Dict[str, float]] = {}
    for name, v in values.items():
        group, attr = name.split('.')
        groups.setdefault(group, {})[attr] = float(v)
    return replace(params, **{g: replace(getattr(params, g), **ch) for g, ch in groups.items()})


@dataclass(frozen=True)
class ParameterCovariance:
    """A covariance over named parameters: names ('group.field'), the values it was computed
    at (``at``; the stored defaults of that calibration) and cov (p, p) in their units."""

    names: Tuple[str, ...]
    at: Tuple[float, ...]
    cov: np.ndarray

    def stale(self, params: object, rtol: float = 1e-9) -> Dict[str, Tuple[float, float]]:
        """The names whose value in ``params`` is not the one the covariance was computed
        at: name -> (stored at, now)."""
        out = {}
        for name, at in zip(self.names, self.at):
            now = get_value(params, name)
            if abs(now - at) > rtol * max(abs(at), 1e-300):
                out[name] = (at, now)
        return out

    def draws(self, params: object, n: int, seed: int = 0) -> list:
        """n FishParams around ``params`` (:func:`draw` about their own values); a draw that
        puts a parameter below zero is refused (every parameter here is non-negative)."""
        mean = [get_value(params, k) for k in self.names]
        xs = draw(mean, self.cov, n, seed)
        bad = np.argwhere(xs < 0.0)
        if bad.size:
            i, j = bad[0]
            raise ValueError('draw %d puts %s at %g < 0: the covariance is too wide for a '
                             'normal distribution' % (i, self.names[j], xs[i, j]))
        return [with_values(params, dict(zip(self.names, x))) for x in xs]


def stored() -> ParameterCovariance:
    """The calibration's covariance as stored in :mod:`tuna_sim.param_covariance` (written
    by ``scripts/calibrate_sim.py --uncertainty --write``)."""
    from . import param_covariance as pc
    return ParameterCovariance(names=tuple(pc.NAMES), at=tuple(pc.AT),
                               cov=np.array(pc.COVARIANCE, float))


# -- sweeps with bands ---------------------------------------------------------------------

BANDED = ('speed_mps', 'tank_speed_mps')
BAND_STATS = ('mean', 'std', 'p5', 'p95')
BAND_COLUMNS = tuple(f'{m}_{s}' for m in BANDED for s in BAND_STATS)


def sweep_with_bands(frequencies: Sequence[float], phase_lags_pi: Sequence[float], cfg: object,
                     table: ParameterCovariance, n: int, seed: int = 0,
                     executor: Optional[object] = None, workers: Optional[int] = None,
                     progress: Optional[Callable[[int, int], None]] = None) -> list:
    """The rows of ``tuna_sim.sweep.run_grid`` at the nominal parameters (cfg.params), each
    with :data:`BAND_COLUMNS`: the band of :data:`BANDED` over the same cells run at ``n``
    parameter draws of ``table`` (:meth:`ParameterCovariance.draws` about cfg.params, seed
    ``seed``; the nominal run is not one of the draws). (n + 1) x cells runs; the cells of
    every run go through ``executor`` (or ``workers`` processes) as run_grid's do."""
    from . import sweep
    stale = table.stale(cfg.params)
    if stale:
        raise ValueError('the stored covariance was computed at other values: %s (rerun '
                         'scripts/calibrate_sim.py --uncertainty --write)' % ', '.join(
                             f'{k} {a:g} (now {b:g})' for k, (a, b) in stale.items()))
    sets = table.draws(cfg.params, n, seed)
    cells = len(frequencies) * len(phase_lags_pi)
    total = cells * (n + 1)

    def run(k: int, params: object) -> list:
        step = (lambda done, _t: progress(k * cells + done, total)) if progress else None
        return sweep.run_grid(frequencies, phase_lags_pi, replace(cfg, params=params),
                              workers=workers, progress=step, executor=executor)

    rows = run(0, cfg.params)
    drawn = [run(k + 1, p) for k, p in enumerate(sets)]
    out = []
    for i, row in enumerate(rows):
        row = dict(row)
        for m in BANDED:
            for s, v in band([d[i][m] for d in drawn]).items():
                row[f'{m}_{s}'] = v
        out.append(row)
    return out


def write_csv(rows: Sequence[Mapping[str, float]], path: str) -> None:
    """tuna_sim.sweep's CSV (its COLUMNS, 6 significant digits) with :data:`BAND_COLUMNS`
    after them."""
    import csv
    from .sweep import COLUMNS
    cols = tuple(COLUMNS) + BAND_COLUMNS
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(cols)
        for r in rows:
            w.writerow(['%.6g' % r[c] for c in cols])
