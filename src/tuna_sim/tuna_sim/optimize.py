"""Gait optimisation on the sweep's pipeline (no ROS): optuna searches the gait, each trial is
one sweep cell (tuna_sim.sweep.simulate: the graph's control stack on the simulator, EM joints,
closed loop by default), and a trial that breaks a limit of the fish is infeasible.

Search space (:class:`SearchSpace`; limits from their one source):
  frequency_hz      f in [lo, hi] within (0, GaitLimits.max_frequency_hz] (8 Hz)
  phase_lag_pi      phi / pi in [0, GaitLimits.max_phase_lag_rad / pi] (1)
  amplitudeK_rad    A_k in [0, joint stop - |offset_k|] (offsets fixed at 0: 0.6 rad)
  drive_mode        cruise | burst (the cpg's choices), or one of them fixed
  bus_voltage_v     fixed (13.5 V), or searched within the simulator's range (1-48 V)
Every gait is checked by the cpg node's own checks (tuna_cpg.node_params.problems, the
parameters the node would get) before it is simulated: a gait the cpg would refuse is never
evaluated (the trial fails with the reason; the space is built so that none arises).

Objectives, from sweep.cell_figures over the second half [T/2, T] of a run from rest:
  speed              speed_mps, maximised: CoM displacement along the mean heading / (T/2)
  cost_of_transport  P / (m g v), minimised; P the mean electrical input power (W)

Limits (constraints c <= 0 feasible), from the coil currents sampled at the control rate:
  current   c_I = max_t |i(t)| / i_lim - 0.99: a bridge that reaches its chopper (within 1 %)
            is over the coil's limit (i_lim = EMJointParams.i_max, 6 A, in cruise; 2 i_max
            for the two coils of burst, 6 A each; 12 A is also the board's cut-off). At
            dt = 2 ms the simulator's chopper overshoots (8.2 A at 40 V against 6.0 A at
            1 ms), so the default dt is the run's (the simulator node's), 1 ms.
  heat      c_T = T_amb + R_th P_loss - T_max (deg C): the steady temperature of the hottest
            coil, P_loss = mean over [T/2, T] of i^2 R_eq (W; the lumped thermal model of
            DisturbanceParams, R_th = 5 K/W), against max_coil_temp (80 deg C). The trials
            are seconds long and the coil's time constant is ~85 s, so the steady value is
            what a long swim reaches, not the temperature at the trial's end.
  speed     c_v = v_min - speed_mps, with the cost_of_transport objective only (a gait that
            barely moves costs least: P ~ A^2 f^2 falls faster than v ~ A f).
Infeasible trials complete with their value and their constraints (optuna's
``Trial.set_constraint``); the TPE sampler takes them (constrained TPE: infeasible trials rank
below every feasible one, by their violation), and the best trial is the best *feasible* one.
A trial whose run fails (a diverged simulation, a NaN objective) is told as failed.

Determinism: trials are asked in batches of ``batch`` (ask/tell; the sampler is reseeded per
batch from (seed, number of the batch's first trial)), evaluated by an executor, and told.
Each evaluation depends only on its parameters and the seed, and the sampler's asks only on
the study's trials, so the trials are the same whatever the number of workers, and a study
resumed from its storage continues as an uninterrupted one would when the earlier runs ended
on a batch boundary. Processes that share a study in an RDB (``--storage``) each salt their
samplers (run_trials' ``salt``): their trials then depend on the timing. The trials run on
an executor of tuna_sim.executors (the sweep's seam: worker processes of this machine, or a
Ray cluster), and a batch's trials are told in trial order whatever the order they finish in.
"""

import csv
import json
import math
import os
import sys
from dataclasses import asdict, dataclass, field, replace
from typing import (Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple,
                    TYPE_CHECKING)

import numpy as np
from tuna_common import constants
from tuna_cpg.cpg import GaitLimits

from .node_params import SIM
from .params import DisturbanceParams, EMJointParams, FishParams

if TYPE_CHECKING:   # the sweep (and its compiled kernel) is loaded when a trial runs
    from . import sweep

OBJECTIVES = {  # name -> (figure, direction, unit)
    'speed': ('speed_mps', 'maximize', 'm/s'),
    'cost_of_transport': ('cost_of_transport', 'minimize', ''),
}
SAMPLERS = ('tpe', 'random')
STUDY_NAME = 'tuna-optimize'
CURRENT_MARGIN = 0.99   # a bridge current reaching 99 % of the chopper limit counts as over
AMPLITUDES = ('amplitude1_rad', 'amplitude2_rad', 'amplitude3_rad')
FIGURES = ('speed_mps', 'head_speed_mps', 'cost_of_transport', 'power_w', 'speed_bl_s',
           'swing1_rad', 'swing2_rad', 'swing3_rad', 'phase_lag12_pi', 'phase_lag23_pi',
           'swing_factor', 'strouhal', 'tank_speed_mps', 'peak_current_a', 'current_limit_a',
           'coil_loss_w', 'coil_temp_c')
PARAMS = ('frequency_hz', 'phase_lag_pi') + AMPLITUDES + ('drive_mode', 'bus_voltage_v')
CSV_COLUMNS = (('trial', 'state', 'feasible', 'objective') + PARAMS + FIGURES
               + ('violations', 'error'))


def _cpg_limits():
    from tuna_cpg.node_params import CPG
    return GaitLimits(), CPG


@dataclass(frozen=True)
class SearchSpace:
    """The gait's search ranges (Hz, units of pi, rad, V). ``drive_modes``: the modes searched
    (one: fixed); ``bus_voltage_v``: (lo, hi) searched, or None for ``fixed_bus_voltage_v``."""

    frequency_hz: Tuple[float, float] = (0.5, GaitLimits.max_frequency_hz)
    phase_lag_pi: Tuple[float, float] = (0.0, GaitLimits.max_phase_lag_rad / math.pi)
    amplitude_rad: Tuple[float, float] = (0.0, constants.JOINT_STOP_RAD)
    offsets_rad: Tuple[float, ...] = (0.0, 0.0, 0.0)
    drive_modes: Tuple[str, ...] = ('cruise', 'burst')
    bus_voltage_v: Optional[Tuple[float, float]] = None
    fixed_bus_voltage_v: float = constants.BUS_VOLTAGE_V

    def problems(self) -> List[str]:
        """Why the space reaches outside what the cpg and the simulator accept ([] if not)."""
        lim, cpg = _cpg_limits()
        out = []

        def span(name: str, r: Tuple[float, float], lo: float, hi: float, open_lo: bool,
                 unit: str) -> None:
            a, b = r
            if not (math.isfinite(a) and math.isfinite(b) and a <= b):
                out.append(f'{name} range {a:g},{b:g} must be two increasing numbers')
            elif a < lo or (open_lo and a <= lo) or b > hi:
                out.append(f'{name} range {a:g},{b:g} must lie in {"(" if open_lo else "["}'
                           f'{lo:g}, {hi:g}] {unit}'.rstrip())
        span('frequency', self.frequency_hz, 0.0, lim.max_frequency_hz, True, 'Hz')
        span('phase lag', self.phase_lag_pi, 0.0, lim.max_phase_lag_rad / math.pi, False,
             '(units of pi)')
        stop = cpg['joint_limit'].default - max(abs(o) for o in self.offsets_rad)
        span('amplitude', self.amplitude_rad, 0.0, min(lim.amplitude_limit_rad, stop), False,
             'rad (the joint stop less the offset)')
        modes = cpg['drive_mode'].choices
        if not self.drive_modes or any(m not in modes for m in self.drive_modes):
            out.append(f'drive modes must be among {", ".join(modes)}')
        v_lo, v_hi = SIM['bus_voltage'].lo, SIM['bus_voltage'].hi
        if self.bus_voltage_v is not None:
            span('bus voltage', self.bus_voltage_v, v_lo, v_hi, False, 'V')
        elif SIM['bus_voltage'].problem(float(self.fixed_bus_voltage_v)):
            out.append(f'bus voltage {self.fixed_bus_voltage_v:g} V outside [{v_lo:g}, '
                       f'{v_hi:g}] V')
        return out

    def suggest(self, trial: Any) -> Dict[str, Any]:
        """One gait from an optuna trial: the PARAMS (bus_voltage_v the fixed one if not
        searched, drive_mode the fixed one if one is given)."""
        p: Dict[str, Any] = {
            'frequency_hz': trial.suggest_float('frequency_hz', *self.frequency_hz),
            'phase_lag_pi': trial.suggest_float('phase_lag_pi', *self.phase_lag_pi)}
        for name in AMPLITUDES:
            p[name] = trial.suggest_float(name, *self.amplitude_rad)
        p['drive_mode'] = (trial.suggest_categorical('drive_mode', list(self.drive_modes))
                           if len(self.drive_modes) > 1 else self.drive_modes[0])
        p['bus_voltage_v'] = (trial.suggest_float('bus_voltage_v', *self.bus_voltage_v)
                              if self.bus_voltage_v is not None
                              else float(self.fixed_bus_voltage_v))
        return p


@dataclass(frozen=True)
class OptimizeConfig:
    """Everything of a study: the objective, the space, each trial's run (``cell``: duration,
    dt, env, controller mode, fin, seed; the gait and bus voltage come from the trial), the
    speed floor of cost_of_transport (m/s), the sampler and its seed, the batch size."""

    objective: str = 'speed'
    space: SearchSpace = field(default_factory=SearchSpace)
    cell: 'sweep.SweepConfig' = field(default_factory=lambda: _sweep().SweepConfig(
        joints='em', controller_mode='closed_loop', dt=SIM['dt'].default))
    min_speed_mps: float = 0.05
    sampler: str = 'tpe'
    seed: int = 0
    batch: int = 8

    def problems(self) -> List[str]:
        out = []
        if self.objective not in OBJECTIVES:
            out.append(f'objective must be one of {", ".join(OBJECTIVES)} (got '
                       f'{self.objective!r})')
        if self.sampler not in SAMPLERS:
            out.append(f'sampler must be one of {", ".join(SAMPLERS)}')
        if self.cell.joints != 'em':
            out.append('the limits are the coils\': the trials need em joints')
        if self.cell.env != 'water':
            out.append('the objectives are of a swim: the trials need water')
        if not (isinstance(self.batch, int) and self.batch >= 1):
            out.append('batch must be a positive integer')
        if self.objective == 'cost_of_transport' and not self.min_speed_mps > 0.0:
            out.append('min speed must be > 0 m/s with the cost_of_transport objective')
        return out + self.space.problems()

    def settings(self) -> Dict[str, Any]:
        """What a study is fixed to (kept in its storage; a resume must match)."""
        c = self.cell
        return {'objective': self.objective, 'space': _plain(asdict(self.space)),
                'duration': c.duration, 'dt': c.dt, 'env': c.env,
                'controller_mode': c.controller_mode, 'estimator': c.estimator,
                'fin_joint': c.params.body.fin_joint, 'seed': self.seed,
                'min_speed_mps': self.min_speed_mps if self.objective != 'speed' else None,
                'sampler': self.sampler, 'batch': self.batch}


def _plain(x: Any) -> Any:
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, dict):
        return {k: _plain(v) for k, v in x.items()}
    return x


class GaitRefused(ValueError):
    """A gait the cpg would refuse (never simulated)."""


def gait_problems(p: Dict[str, Any], offsets: Sequence[float]) -> List[str]:
    """What the cpg node (tuna_cpg.node_params) and the simulator and controller nodes
    would refuse of this trial's gait and bus voltage, asked of their own parameter tables."""
    from tuna_cpg import node_params as cpg_params
    from tuna_joint_control.node_params import CONTROLLER
    values = {'frequency': float(p['frequency_hz']),
              'phase_lag': float(p['phase_lag_pi']) * math.pi,
              'amplitudes': [float(p[a]) for a in AMPLITUDES],
              'offsets': [float(o) for o in offsets], 'drive_mode': p['drive_mode']}
    out = [f'{k} {why}' for k, v in values.items()
           if (why := cpg_params.CPG[k].problem(v))]
    out += cpg_params.problems(values)
    v = float(p['bus_voltage_v'])
    out += [f'bus_voltage {why}' for why in (SIM['bus_voltage'].problem(v),
                                             CONTROLLER['bus_voltage'].problem(v)) if why]
    return list(dict.fromkeys(out))


def _sweep() -> Any:
    from . import sweep
    return sweep


def trial_cell(cfg: OptimizeConfig, p: Dict[str, Any]) -> 'sweep.SweepConfig':
    """The sweep cell of a trial's gait."""
    return replace(cfg.cell, amplitudes=tuple(float(p[a]) for a in AMPLITUDES),
                   offsets=tuple(cfg.space.offsets_rad), drive_mode=p['drive_mode'],
                   bus_voltage=float(p['bus_voltage_v']), seed=cfg.seed)


def coil_figures(run: Dict[str, np.ndarray], drive_mode: str,
                 joint: EMJointParams = EMJointParams(),
                 thermal: DisturbanceParams = DisturbanceParams()) -> Dict[str, float]:
    """Current and heat of a sweep.simulate run (em joints), samples at the control rate:
    peak_current_a = max |i| (bridge, A) and current_limit_a its chopper limit i_lim for the
    drive mode; coil_loss_w = max over joints of mean_{[T/2, T]} i^2 R_eq (W); coil_temp_c =
    T_amb + R_th coil_loss_w (deg C), the steady temperature of the hottest coil."""
    r_eq, _, _, i_lim = joint.mode_constants(drive_mode)
    t, i = run['t'], run['current']
    half = t >= t[-1] - 0.5 * (t[-1] - t[0] + (t[1] - t[0]))
    loss = float(np.max(np.mean(i[half] ** 2, axis=0) * r_eq))
    return {'peak_current_a': float(np.max(np.abs(i))), 'current_limit_a': float(i_lim),
            'coil_loss_w': loss,
            'coil_temp_c': thermal.ambient_temp + thermal.thermal_resistance * loss}


def head_speed(run: Dict[str, np.ndarray]) -> float:
    """The head's straight-line displacement over [T/2, T] / its span (m/s): the mean speed
    `tuna run`'s summary reports from the odometry (tuna_bringup.analysis.mean_speed over
    second_half), here from the same states; the head at t = T/2 is the sample before the
    window's first (the odometry starts at t = 0, the run's samples one period later)."""
    t, obs = run['t'], run['obs']
    period = t[1] - t[0]
    times = np.concatenate([[t[0] - period], t])
    xy = np.vstack([[np.nan, np.nan], obs[:, 2:4]])
    k = int(np.searchsorted(times, 0.5 * (times[0] + times[-1]) - 1e-12))
    if k == 0:
        return math.nan
    return float(math.hypot(xy[-1, 0] - xy[k, 0], xy[-1, 1] - xy[k, 1])
                 / (times[-1] - times[k]))


def evaluate(cfg: OptimizeConfig, p: Dict[str, Any]) -> Dict[str, float]:
    """The figures of one trial's gait (FIGURES); GaitRefused, before any simulation, for a
    gait the cpg (or a node for the bus voltage) would refuse."""
    why = gait_problems(p, cfg.space.offsets_rad)
    if why:
        raise GaitRefused('; '.join(why))
    sweep = _sweep()
    cell = trial_cell(cfg, p)
    params = cell.params
    run = sweep.simulate(p['frequency_hz'], p['phase_lag_pi'], cell)
    fig = sweep.cell_figures(p['frequency_hz'], p['phase_lag_pi'], run, cell.env,
                             cell.tank_length)
    out = {k: fig[k] for k in FIGURES if k in fig}
    for j in range(3):
        out[f'swing{j + 1}_rad'] = fig[f'amplitude{j + 1}_rad']
    out['head_speed_mps'] = head_speed(run)
    out.update(coil_figures(run, p['drive_mode'], replace(params.joint, v_bus=cell.bus_voltage),
                            params.disturbance))
    return out


def constraints(cfg: OptimizeConfig, fig: Dict[str, float]) -> Tuple[Dict[str, float], List[str]]:
    """The constraint values by name (current, heat, and speed with cost_of_transport; c <= 0
    feasible, see the module docstring) and the reasons of those violated."""
    thermal = cfg.cell.params.disturbance
    c = [fig['peak_current_a'] / fig['current_limit_a'] - CURRENT_MARGIN,
         fig['coil_temp_c'] - thermal.max_coil_temp]
    why = []
    if c[0] > 0.0:
        why.append(f'coil current {fig["peak_current_a"]:.2f} A reaches the '
                   f'{fig["current_limit_a"]:g} A limit')
    if c[1] > 0.0:
        why.append(f'coil at {fig["coil_temp_c"]:.0f} degC over {thermal.max_coil_temp:g} degC')
    if cfg.objective == 'cost_of_transport':
        v = fig['speed_mps']
        c.append(cfg.min_speed_mps - v if math.isfinite(v) else math.inf)
        if c[-1] > 0.0:
            why.append(f'speed {v:.3f} m/s under {cfg.min_speed_mps:g} m/s')
    return dict(zip(('current', 'heat', 'speed'), c)), why


def _task(args: Tuple[int, Dict[str, Any], OptimizeConfig]) -> Tuple[int, Dict[str, Any], str]:
    number, p, cfg = args
    try:
        return number, evaluate(cfg, p), ''
    except GaitRefused as exc:
        return number, {}, f'refused by the cpg: {exc}'
    except (ValueError, FloatingPointError, ArithmeticError) as exc:
        return number, {}, f'{type(exc).__name__}: {exc}'


def storage_url(out_dir: str, storage: Optional[str]) -> str:
    """The study's storage: ``storage`` (an RDB URL) or the SQLite file DIR/optuna.db."""
    return storage or 'sqlite:///' + os.path.abspath(os.path.join(out_dir, 'optuna.db'))


def _sampler(cfg: OptimizeConfig, first_number: int, salt: Optional[int] = None) -> Any:
    """The sampler of the batch whose first trial is ``first_number``, seeded from (seed,
    first_number) and, for a process that shares its study, its ``salt``."""
    import optuna
    entropy = [cfg.seed, first_number] + ([salt] if salt is not None else [])
    seed = int(np.random.SeedSequence(entropy).generate_state(1)[0])
    if cfg.sampler == 'random':
        return optuna.samplers.RandomSampler(seed=seed)
    return optuna.samplers.TPESampler(seed=seed)   # multivariate; reads the constraints


def open_study(cfg: OptimizeConfig, storage: str, study_name: str = STUDY_NAME,
               tries: int = 20) -> Any:
    """Create the study or load it from ``storage``; ValueError if it was made with other
    settings (listed). Processes that open one storage at once race to create its tables and
    the study: the loser of a race tries again (``tries`` times, 0.25 s apart)."""
    import time
    import optuna
    from sqlalchemy.exc import SQLAlchemyError
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    settings = cfg.settings()
    study = None
    for _ in range(tries):
        try:
            try:
                study = optuna.load_study(study_name=study_name, storage=storage,
                                          sampler=_sampler(cfg, 0))
            except KeyError:
                study = optuna.create_study(study_name=study_name, storage=storage,
                                            direction=OBJECTIVES[cfg.objective][1],
                                            sampler=_sampler(cfg, 0))
                study.set_user_attr('settings', json.dumps(settings, sort_keys=True))
                return study
            if 'settings' in study.user_attrs:
                break
        except (optuna.exceptions.DuplicatedStudyError, SQLAlchemyError):
            pass
        time.sleep(0.25)   # another process is creating the tables or the study
    if study is None or 'settings' not in study.user_attrs:
        raise ValueError(f'the study {study_name!r} in {storage} could not be opened (or has '
                         'no tuna optimize settings)')
    old = json.loads(study.user_attrs['settings'])
    diff = [f'{k}: {old.get(k)!r} in the study, {v!r} now' for k, v in settings.items()
            if old.get(k) != _plain(v)]
    if diff:
        raise ValueError(f'the study {study_name!r} in {storage} was run with other settings '
                         '(another --out or --study-name starts a new one): ' + '; '.join(diff))
    return study


def fail_stale(study: Any) -> int:
    """Mark every trial still running as failed ('interrupted'); their number. Only for a
    study one process runs (the SQLite file of DIR): a shared RDB's running trials may be
    another process's."""
    import optuna
    stale = study.get_trials(deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))
    for t in stale:
        study._storage.set_trial_user_attr(t._trial_id, 'error', 'interrupted')
        study.tell(t.number, state=optuna.trial.TrialState.FAIL)
    return len(stale)


def run_trials(study: Any, cfg: OptimizeConfig, n_trials: int, executor: Any,
               progress: Optional[Callable[[int, int, Any], None]] = None,
               salt: Optional[int] = None) -> None:
    """Ask, evaluate (on ``executor``, tuna_sim.executors) and tell ``n_trials`` more trials
    in batches of ``cfg.batch``, each batch's in trial order; ``progress(done, n_trials,
    best)`` after each (best: best_trial(study) or None). If it is interrupted
    (KeyboardInterrupt), the batch's trials not yet told are told failed ('interrupted')
    before the exception goes on. ``salt``: a number of this process's own
    when other processes ask trials of the same study (an RDB), so that two that start a
    batch at the same trial count do not ask the same gaits; the trials then depend on the
    processes' timing (None: reproducible)."""
    import optuna
    done = 0
    while done < n_trials:
        study.sampler = _sampler(cfg, len(study.trials), salt)
        pending: Dict[int, Any] = {}   # asked, not yet told
        try:
            for _ in range(min(cfg.batch, n_trials - done)):
                t = study.ask()
                pending[t.number] = t
            tasks = [(n, cfg.space.suggest(t), cfg) for n, t in pending.items()]
            params = {n: p for n, p, _ in tasks}
            order = sorted(pending)   # told in this order: the study's, whatever finishes first
            arrived: Dict[int, Tuple[Dict[str, Any], str]] = {}
            for number, fig, error in executor.imap_unordered(_task, tasks):
                arrived[number] = (fig, error)
                while order and order[0] in arrived:
                    n = order.pop(0)
                    _tell(study, cfg, pending.pop(n), params[n], *arrived.pop(n))
                    done += 1
                    if progress:
                        progress(done, n_trials, best_trial(study, cfg.objective))
        except BaseException:
            running = {t.number for t in study.get_trials(
                deepcopy=False, states=(optuna.trial.TrialState.RUNNING,))}
            for number, t in pending.items():
                if number in running:
                    t.set_user_attr('error', 'interrupted')
                    study.tell(number, state=optuna.trial.TrialState.FAIL)
            raise


def _tell(study: Any, cfg: OptimizeConfig, trial: Any, p: Dict[str, Any],
          fig: Dict[str, float], error: str) -> None:
    """Tell one evaluated trial: its figures, limits and objective, or its failure."""
    import optuna
    for k in ('drive_mode', 'bus_voltage_v'):
        trial.set_user_attr(k, p[k])
    if error:
        trial.set_user_attr('error', error)
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
        return
    c, why = constraints(cfg, fig)
    trial.set_user_attr('figures', fig)
    trial.set_user_attr('violations', why)
    for key, value in c.items():
        trial.set_constraint(key, value)   # the sampler's and feasible()
    value = fig[OBJECTIVES[cfg.objective][0]]
    if cfg.objective == 'cost_of_transport' and not math.isfinite(value):
        value = math.inf   # no forward swim (infeasible by the speed floor)
    if math.isnan(value):
        trial.set_user_attr('error', 'the objective is NaN')
        study.tell(trial, state=optuna.trial.TrialState.FAIL)
    else:
        study.tell(trial, value)


def feasible(t: Any) -> bool:
    """A complete trial within every limit."""
    import optuna
    return (t.state == optuna.trial.TrialState.COMPLETE and bool(t.constraints)
            and all(c <= 0.0 for c in t.constraints.values()))


def best_trial(study: Any, objective: str) -> Any:
    """The best feasible complete trial (None if none); ties to the lowest number."""
    ok = [t for t in study.get_trials(deepcopy=False) if feasible(t) and math.isfinite(t.value)]
    if not ok:
        return None
    sign = -1.0 if OBJECTIVES[objective][1] == 'maximize' else 1.0
    return min(ok, key=lambda t: (sign * t.value, t.number))


def trial_row(t: Any) -> Dict[str, Any]:
    """One CSV row of a trial (CSV_COLUMNS)."""
    p = dict(t.params)
    p.update({k: t.user_attrs[k] for k in ('drive_mode', 'bus_voltage_v') if k in t.user_attrs})
    row: Dict[str, Any] = {'trial': t.number, 'state': t.state.name,
                           'feasible': int(feasible(t)),
                           'objective': t.value if t.value is not None else math.nan}
    row.update({k: p.get(k, math.nan) for k in PARAMS})
    fig = t.user_attrs.get('figures', {})
    row.update({k: fig.get(k, math.nan) for k in FIGURES})
    row['violations'] = '; '.join(t.user_attrs.get('violations', []))
    row['error'] = t.user_attrs.get('error', '')
    return row


def write_csv(rows: Iterable[Dict[str, Any]], path: str) -> None:
    """One row per trial, CSV_COLUMNS; numbers as repr (exact: the best row's objective is
    the value in best.yaml)."""
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        for r in rows:
            w.writerow([repr(float(v)) if isinstance(v, float) else v
                        for v in (r[c] for c in CSV_COLUMNS)])


def best_config(t: Any, cfg: OptimizeConfig, n_trials: int) -> Dict[str, Any]:
    """A `tuna run --config` file of the best trial's gait with the trials' own run settings
    (duration, seed, dt, env, fin, controller), and an ``optimizer`` section the launcher
    does not use: the objective and the figures the optimiser measured."""
    row = trial_row(t)
    c = cfg.cell
    fig = t.user_attrs['figures']
    return {
        'duration': float(c.duration), 'seed': int(cfg.seed),
        'gait': {'frequency': float(row['frequency_hz']),
                 'phase_lag_pi': float(row['phase_lag_pi']),
                 'amplitudes': [float(row[a]) for a in AMPLITUDES],
                 'offsets': [float(o) for o in cfg.space.offsets_rad],
                 'drive_mode': row['drive_mode']},
        'sim': {'joints': c.joints, 'env': c.env, 'fin_joint': c.params.body.fin_joint,
                'bus_voltage': float(row['bus_voltage_v']), 'dt': float(c.dt)},
        'controller': {'mode': c.controller_mode, 'estimator': c.estimator},
        'optimizer': dict({'objective': cfg.objective, 'trial': t.number,
                           'trials': n_trials, 'value': float(t.value)},
                          **{k: float(fig[k]) for k in FIGURES}),
    }


def pareto_front(points: Sequence[Tuple[float, float]]) -> List[int]:
    """Indices of the (speed, cost of transport) points no other point dominates (faster and
    no dearer, or as fast and cheaper), in order of speed."""
    idx = sorted(range(len(points)), key=lambda i: (-points[i][0], points[i][1]))
    out, best_cost = [], math.inf
    for i in idx:
        if points[i][1] < best_cost:
            out.append(i)
            best_cost = points[i][1]
    return sorted(out, key=lambda i: points[i][0])


def importances(study: Any, objective: str) -> Dict[str, float]:
    """Parameter importances of the objective over the feasible trials, optuna's PED-ANOVA
    evaluator (no scikit-learn); {} with fewer than two feasible trials."""
    import optuna
    ok = [t for t in study.get_trials(deepcopy=False) if feasible(t) and math.isfinite(t.value)]
    if len(ok) < 2:
        return {}
    sub = optuna.create_study(direction=OBJECTIVES[objective][1])
    sub.add_trials(ok)
    try:
        return dict(optuna.importance.get_param_importances(
            sub, evaluator=optuna.importance.PedAnovaImportanceEvaluator()))
    except (ValueError, RuntimeError):
        return {}


def plot(study: Any, cfg: OptimizeConfig, out_dir: str) -> List[str]:
    """history.png (objective per trial, best feasible so far), pareto.png (speed against
    cost of transport, the feasible front), importances.png; returns the paths."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    name, direction, unit = OBJECTIVES[cfg.objective]
    trials = [t for t in study.get_trials(deepcopy=False) if t.value is not None]
    paths = []

    fig, ax = plt.subplots(figsize=(7, 4.2))
    ok = [t for t in trials if feasible(t) and math.isfinite(t.value)]
    bad = [t for t in trials if not feasible(t) and math.isfinite(t.value)]
    ax.plot([t.number for t in bad], [t.value for t in bad], 'x', color='0.6',
            label='over a limit')
    ax.plot([t.number for t in ok], [t.value for t in ok], 'o', ms=4, label='feasible')
    best, xs, ys = None, [], []
    for t in sorted(ok, key=lambda t: t.number):
        if best is None or (t.value > best if direction == 'maximize' else t.value < best):
            best = t.value
        xs.append(t.number)
        ys.append(best)
    if xs:
        ax.step(xs, ys, where='post', color='C3', label='best so far')
    ax.set_xlabel('trial')
    ax.set_ylabel(f'{name} ({unit})' if unit else name)
    ax.set_title(f'tuna optimize: {cfg.objective} ({direction}d)')
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    paths.append(os.path.join(out_dir, 'history.png'))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for group, style, label in ((bad, 'x', 'over a limit'), (ok, 'o', 'feasible')):
        pts = [(t.user_attrs['figures']['speed_mps'], t.user_attrs['figures']
                ['cost_of_transport']) for t in group]
        pts = [pt for pt in pts if math.isfinite(pt[0]) and math.isfinite(pt[1])]
        ax.plot([pt[0] for pt in pts], [pt[1] for pt in pts], style, ms=4,
                color='0.6' if group is bad else 'C0', label=label)
        if group is ok and pts:
            front = [pts[i] for i in pareto_front(pts)]
            ax.plot([pt[0] for pt in front], [pt[1] for pt in front], '-o', color='C3', ms=5,
                    label='Pareto front (feasible)')
    ax.set_xlabel('speed (m/s)')
    ax.set_ylabel('cost of transport')
    ax.set_yscale('log')
    ax.grid(True, alpha=0.3, which='both')
    ax.legend()
    ax.set_title('speed against cost of transport')
    fig.tight_layout()
    paths.append(os.path.join(out_dir, 'pareto.png'))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    imp = importances(study, cfg.objective)
    fig, ax = plt.subplots(figsize=(7, 3.6))
    if imp:
        keys = list(imp)[::-1]
        ax.barh(keys, [imp[k] for k in keys], color='C0')
        ax.set_xlabel('importance (PED-ANOVA, feasible trials)')
    else:
        ax.text(0.5, 0.5, 'too few feasible trials for importances', ha='center',
                transform=ax.transAxes)
        ax.set_axis_off()
    ax.set_title(f'what the {cfg.objective} depends on')
    fig.tight_layout()
    paths.append(os.path.join(out_dir, 'importances.png'))
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths


def write_outputs(study: Any, cfg: OptimizeConfig, out_dir: str,
                  plots: bool = True) -> Tuple[Any, List[str]]:
    """trials.csv, best.yaml (when a feasible trial exists) and the plots in out_dir, from
    every trial of the study; (best trial or None, paths written)."""
    import yaml
    trials = study.get_trials(deepcopy=False)
    paths = [os.path.join(out_dir, 'trials.csv')]
    write_csv((trial_row(t) for t in trials), paths[0])
    best = best_trial(study, cfg.objective)
    best_path = os.path.join(out_dir, 'best.yaml')
    if best is not None:
        name = OBJECTIVES[cfg.objective][0]
        with open(best_path, 'w', encoding='utf-8') as fh:
            fh.write(f'# tuna optimize: the best feasible of {len(trials)} trials, '
                     f'{cfg.objective} {best.value!r}; run it with tuna run --config '
                     f'{os.path.basename(best_path)}\n# ({name} as sweep.cell_figures; '
                     'head_speed_mps is what the run summary reports as mean speed)\n')
            yaml.safe_dump(best_config(best, cfg, len(trials)), fh, sort_keys=False)
        paths.append(best_path)
    elif os.path.exists(best_path):
        os.remove(best_path)
    if plots:
        paths += plot(study, cfg, out_dir)
    return best, paths


def progress_line(stream: Any = sys.stderr, objective: str = 'speed',
                  width: int = 24) -> Callable[[int, int, Any], None]:
    """Progress with the best so far on ``stream``: a bar redrawn in place on a terminal, one
    line per trial otherwise."""
    tty = hasattr(stream, 'isatty') and stream.isatty()
    unit = OBJECTIVES[objective][2]

    def show(done: int, total: int, best: Any) -> None:
        text = 'no feasible trial yet'
        if best is not None:
            text = 'best %s %.4g%s (trial %d)' % (objective, best.value,
                                                  ' ' + unit if unit else '', best.number)
        if tty:
            k = int(round(width * done / max(total, 1)))
            stream.write('\r[%s%s] %d/%d trials  %s'
                         % ('#' * k, '.' * (width - k), done, total, text))
            if done >= total:
                stream.write('\n')
        else:
            stream.write('trial %d/%d  %s\n' % (done, total, text))
        stream.flush()
    return show


def make_config(objective: str, duration: float = 10.0, dt: float = SIM['dt'].default,
                env: str = 'water', fin: str = 'rigid', controller_mode: str = 'closed_loop',
                seed: int = 0,
                space: Optional[SearchSpace] = None, min_speed_mps: float = 0.05,
                sampler: str = 'tpe', batch: int = 8) -> OptimizeConfig:
    """An OptimizeConfig from the CLI's values."""
    cell = _sweep().SweepConfig(joints='em', controller_mode=controller_mode,
                                duration=duration, dt=dt, env=env, seed=seed,
                                params=FishParams().with_fin_joint(fin))
    return OptimizeConfig(objective=objective, space=space or SearchSpace(), cell=cell,
                          min_speed_mps=min_speed_mps, sampler=sampler, seed=seed, batch=batch)
