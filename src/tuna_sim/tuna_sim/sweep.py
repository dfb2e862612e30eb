"""Gait sweeps on the simulator core (no ROS): one run per (frequency, phase lag) cell.

Joints:
  'ideal' the joints follow theta_k = A_k sin(2 pi f t - (k - 1) phi) exactly (0.5 s ramp).
  'em'    the nodes' cores in one process: tuna_cpg.cpg.Cpg -> one
          tuna_joint_control.controller.JointControllerCore per joint (its default servo,
          open_loop unless told otherwise, fast estimator) at ``control_rate`` (100 Hz) on the
          Hall readings of the simulator's sensor model -> coil voltages held over the
          control period.

Figures per cell, over the second half of the run [T/2, T] (samples at the control rate):
  speed_mps          mean forward speed: CoM displacement along the mean heading / (T/2)
  speed_bl_s         speed_mps / body length (m of the straight chain, head tip to fin tip)
  amplitudeK_rad     half the peak-to-peak of joint angle k
  phase_lagKL_pi     phase of joint K minus phase of joint L at the gait frequency (DFT),
                     wrapped to (-pi, pi], in units of pi (positive: L lags K)
  swing_factor       A_head / A_tail: half peak-to-peak of the lateral excursion of the head
                     tip over that of the caudal fin tip; lateral = across the mean heading,
                     linear drift removed (water) or the y coordinate (air-pivot)
  strouhal           f * (fin-tip lateral peak-to-peak) / speed_mps
  power_w            mean electrical input power sum V_k i_k (W), from the integrated energy;
                     NaN for ideal joints (no coils)
  cost_of_transport  power_w / (m g speed_mps) (m: robot mass, g: standard gravity)
  tank_speed_mps     a tank trial from rest (water; NaN in air): s / t at the first sample
                     where the CoM has gone s >= tank_length - body_length from its start
                     (tail at one wall, nose at the other), else at the run's end; the paper
                     measured Table III in a 1.5 m glass tank, too short for the second-half
                     window at 3 Hz (the fish covers ~1.4 m in 10 s there)

:func:`run_grid` spreads the cells over an executor (tuna_sim.executors: worker processes of
this machine, forked so that the compiled kernel is shared, or a Ray cluster); the rows are in
cell order whatever the order the cells finish in.

The robot is ``SweepConfig.params``; e.g. ``FishParams().with_fin_joint('passive')`` puts the
caudal fin on its passive spring-damper joint (``tuna sweep --fin passive``).
"""

import csv
import math
import multiprocessing as mp
import sys
from dataclasses import dataclass, field, replace
from typing import Any, Callable, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from tuna_common import constants

from .joints import travelling_wave
from .params import COMMAND_DELAY_S, FishParams
from .simulator import FishSimulator
from .stack import ControlStack

G = constants.GRAVITY
COLUMNS = ('frequency_hz', 'phase_lag_pi', 'speed_mps', 'speed_bl_s', 'amplitude1_rad',
           'amplitude2_rad', 'amplitude3_rad', 'phase_lag12_pi', 'phase_lag23_pi',
           'swing_factor', 'strouhal', 'power_w', 'cost_of_transport', 'tank_speed_mps')
FIG17_AMPLITUDES = constants.FIG17_AMPLITUDES_RAD
TANK_LENGTH = 1.5  # m: the glass tank of the paper's Table III (1.5 x 0.5 x 0.5 m)


@dataclass(frozen=True)
class SweepConfig:
    """Everything of a cell except (frequency, phase lag); SI units, rad.

    dt (s) is the integrator step: 2 ms, where halving it moves the Fig. 17 speed by
    ~1e-4 % with EM joints and ~1e-8 % with ideal joints (bench/bench_sim.py); with the
    passive fin joint 1 ms and 2 ms differ by under 0.05 % in speed. tank_length (m) sets
    the tank trial of ``tank_speed_mps``. EM joints: ``servo`` (kp V/rad, kd V s/rad) replaces
    the controllers' default servo gains (None: keep them), ``command_delay`` (s, a multiple
    of dt, at most one control period) is the latency from the angle sample to the bridge
    (:func:`tuna_sim.coil.prototype_drive` sets both with the control rate and dt).
    """

    duration: float = 10.0
    joints: str = 'ideal'
    env: str = 'water'
    bus_voltage: float = constants.BUS_VOLTAGE_V
    amplitudes: Tuple[float, ...] = FIG17_AMPLITUDES
    offsets: Optional[Tuple[float, ...]] = None
    drive_mode: str = 'cruise'
    dt: float = 0.002
    control_rate: float = constants.CONTROL_RATE_HZ
    ramp: float = 0.5
    controller_mode: str = 'open_loop'
    estimator: str = 'fast'
    seed: int = 0
    tank_length: float = TANK_LENGTH
    params: FishParams = field(default_factory=FishParams)
    servo: Optional[Tuple[float, float]] = None
    command_delay: float = COMMAND_DELAY_S


def _servo_config(cfg: SweepConfig) -> Callable[[int], object]:
    """The controllers' configuration with ``cfg.servo``'s gains (every joint alike), as
    ControlStack.build's ``config``; the rest as the stack's own default."""
    from tuna_joint_control.controller import JointControllerConfig, ServoGains
    shared = JointControllerConfig(
        mode=cfg.controller_mode, estimator=cfg.estimator, bus_voltage=cfg.bus_voltage,
        swing_loop='gait' if cfg.controller_mode == 'closed_loop' else 'joint',
        servo=ServoGains(kp=cfg.servo[0], kd=cfg.servo[1]))
    return lambda i: shared


def _em_stack(cfg: SweepConfig, freq: float, lag: float, n: int) -> ControlStack:
    from tuna_cpg.cpg import GaitCommand
    offs = tuple(cfg.offsets) if cfg.offsets is not None else (0.0,) * n
    config = None if cfg.servo is None else _servo_config(cfg)
    return ControlStack.build(GaitCommand(freq, lag, tuple(cfg.amplitudes), offs,
                                          cfg.drive_mode),
                              controller_mode=cfg.controller_mode, estimator=cfg.estimator,
                              bus_voltage=cfg.bus_voltage, n_joints=n, env=cfg.env,
                              config=config, rate_hz=cfg.control_rate)


def cell_simulator(cfg: SweepConfig) -> FishSimulator:
    """The simulator of a cell of ``cfg`` at rest (EM joints on cfg's bus voltage)."""
    params = cfg.params
    if cfg.joints == 'em':
        params = replace(params, joint=replace(params.joint, v_bus=cfg.bus_voltage))
    return FishSimulator(params, joints=cfg.joints, env=cfg.env, seed=cfg.seed, dt=cfg.dt)


def simulate(frequency_hz: float, phase_lag_pi: float, cfg: SweepConfig
             ) -> Dict[str, np.ndarray]:
    """Run one cell; returns time series at the control rate: t (s), obs (m, 10) of
    :meth:`FishSimulator.observe`, theta (m, n) (rad), fin (m,) the passive fin joint angle
    (rad, zeros for the rigid fin), energy (m,) (J), current (m, n) the bridge currents (A,
    zeros for ideal joints), volts (m, n) the servo commands of each control period (V,
    after the bus clamp; zeros for ideal joints)."""
    sim = cell_simulator(cfg)
    n = sim.n
    lag = phase_lag_pi * math.pi
    period = 1.0 / cfg.control_rate
    steps = int(round(cfg.duration * cfg.control_rate))
    obs = np.empty((steps, 10))
    theta = np.empty((steps, n))
    fin = np.zeros(steps)
    energy = np.empty(steps)
    current = np.zeros((steps, n))
    volts = np.zeros((steps, n))
    t = np.empty(steps)
    if cfg.joints == 'ideal':
        gait = travelling_wave(frequency_hz, cfg.amplitudes, lag, cfg.offsets, ramp=cfg.ramp)
        sim.step(0.0, prescribed=gait)
        if sim.uses_kernel:
            _ideal_kernel_loop(sim, steps, period, t, obs, theta, fin)
            energy[:] = 0.0
        for k in range(0 if sim.uses_kernel else steps):
            sim.step(period, prescribed=gait)
            t[k] = sim.t
            obs[k] = sim.observe()
            theta[k] = sim.joint_angles()
            fin[k] = sim.fin_angle()
            energy[k] = 0.0
    else:
        stack = _em_stack(cfg, frequency_hz, lag, n)
        period_ns = int(round(1e9 / cfg.control_rate))
        for k in range(steps):
            step = stack.control(k * period_ns, sim.sensors.hall(sim.joint_angles()))
            sim.step_command(period, step.volts, step.drive_mode, cfg.command_delay)
            volts[k] = step.volts
            t[k] = sim.t
            obs[k] = sim.observe()
            theta[k] = sim.joint_angles()
            fin[k] = sim.fin_angle()
            energy[k] = sim.electrical_energy()
            current[k] = sim.currents()
    return {'t': t, 'obs': obs, 'theta': theta, 'fin': fin, 'energy': energy, 'current': current,
            'volts': volts, 'mass': np.array(sim.model.total_mass),
            'body_length': np.array(float(np.sum(sim.model.length)))}


def _ideal_kernel_loop(sim: FishSimulator, steps: int, period: float, t: np.ndarray,
                       obs: np.ndarray, theta: np.ndarray, fin: np.ndarray) -> None:
    """The ideal-joint run straight on the kernel: the prescription of the whole run is
    tabulated once at every RK4 stage time (one vectorised call), then each control period
    is one kernel call and one snapshot."""
    from . import fastmodel
    m = int(round(period / sim.dt))
    total = steps * m
    table = sim.prescription_table((2 * sim._k + np.arange(2 * total + 1)) * (0.5 * sim.dt))
    em, jt = sim._kernel_joint_tables()
    water = sim._nb == 3
    volts = np.zeros(sim.n)
    y = sim._y
    for k in range(steps):
        a = 2 * k * m
        y = fastmodel.integrate(y, m, sim.dt, sim.n, water, True, sim._k_bt, sim._k_sc, em, jt,
                                volts, table[a:a + 2 * m + 1], sim._energy)
        e = a + 2 * m
        obs[k] = fastmodel.observe(y, sim.n, water, True, sim._k_bt, sim._k_sc, table[e, 0],
                                   table[e, 1])
        theta[k] = table[e, 0]
        if sim.passive_fin:
            fin[k] = y[sim._nr - 1]
        sim._k += m
        t[k] = sim.t
    sim._y = y


def _phase(x: np.ndarray, t: np.ndarray, f: float) -> float:
    z = np.sum((x - x.mean()) * np.exp(-2j * math.pi * f * t))
    return float(np.angle(z))


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def tank_speed(run: Dict[str, np.ndarray], free_length: float) -> float:
    """Mean speed (m/s) of a tank trial from rest in a :func:`simulate` run.

    s(t) = |p(t) - p(t_0)|, p the CoM (world x, y), t_0 the first sample (one control period
    after the start from rest). The trial ends at the first sample t_e with
    s(t_e) >= free_length (m), or at the run's last sample: speed = s(t_e) / (t_e - t_0).
    """
    t, obs = run['t'], run['obs']
    s = np.hypot(obs[:, 0] - obs[0, 0], obs[:, 1] - obs[0, 1])
    hit = np.nonzero(s >= free_length)[0]
    k = int(hit[0]) if hit.size else len(t) - 1
    return float(s[k] / (t[k] - t[0])) if k > 0 else math.nan


def cell_figures(frequency_hz: float, phase_lag_pi: float, run: Dict[str, np.ndarray],
                 env: str = 'water', tank_length: float = TANK_LENGTH) -> Dict[str, float]:
    """The CSV figures of one cell (see module docstring) from :func:`simulate` output."""
    t, obs, th, en = run['t'], run['obs'], run['theta'], run['energy']
    half = t >= t[-1] - 0.5 * (t[-1] - t[0] + (t[1] - t[0]))
    th2 = th[half]
    ob = obs[half]
    tt = t[half]
    span = tt[-1] - tt[0]
    psi_m = float(np.mean(ob[:, 4]))
    ex, ey = math.cos(psi_m), math.sin(psi_m)
    speed = float(((ob[-1, 0] - ob[0, 0]) * ex + (ob[-1, 1] - ob[0, 1]) * ey) / span)

    def lateral(px: np.ndarray, py: np.ndarray) -> np.ndarray:
        if env != 'water':
            return py
        lat = -px * ey + py * ex
        return lat - np.polyval(np.polyfit(tt, lat, 1), tt)

    head = lateral(ob[:, 5], ob[:, 6])
    tail = lateral(ob[:, 7], ob[:, 8])
    tail_pp = float(np.ptp(tail))
    out = {'frequency_hz': frequency_hz, 'phase_lag_pi': phase_lag_pi, 'speed_mps': speed,
           'speed_bl_s': speed / float(run['body_length'])}
    n = th.shape[1]
    for j in range(3):
        out['amplitude%d_rad' % (j + 1)] = 0.5 * float(np.ptp(th2[:, j])) if j < n else math.nan
    ph = [_phase(th2[:, j], tt, frequency_hz) for j in range(n)]
    out['phase_lag12_pi'] = _wrap_pi(ph[0] - ph[1]) / math.pi if n > 1 else math.nan
    out['phase_lag23_pi'] = _wrap_pi(ph[1] - ph[2]) / math.pi if n > 2 else math.nan
    out['swing_factor'] = float(np.ptp(head) / tail_pp) if tail_pp > 0 else math.nan
    out['strouhal'] = frequency_hz * tail_pp / speed if speed > 0 else math.nan
    de = float(en[half][-1] - en[half][0])
    power = de / span if de > 0 else math.nan
    out['power_w'] = power
    out['cost_of_transport'] = (power / (float(run['mass']) * G * speed)
                                if speed > 0 and math.isfinite(power) else math.nan)
    out['tank_speed_mps'] = (tank_speed(run, tank_length - float(run['body_length']))
                             if env == 'water' else math.nan)
    return out


def speed_rise(frequency_hz: float, run: Dict[str, np.ndarray], fraction: float = 0.9
               ) -> Tuple[float, float]:
    """(steady speed m/s, rise time s) of a water run of :func:`simulate`.

    Steady speed V = CoM displacement along +x (the start heading) over the second half of
    the run / its duration. Speed trace: one-gait-period moving window,
    v(t_c) = (x(t + P) - x(t)) / P with P = 1 / f, stamped at the window centre t_c = t + P/2.
    Rise time: first t_c with v >= fraction * V, linearly interpolated between samples (so
    it varies continuously with the parameters); NaN if never reached.
    """
    t, x = run['t'], run['obs'][:, 0]
    dt = float(t[1] - t[0])
    w = max(1, int(round(1.0 / (frequency_hz * dt))))
    v = (x[w:] - x[:-w]) / (t[w:] - t[:-w])
    tc = 0.5 * (t[w:] + t[:-w])
    half = int(np.searchsorted(t, t[-1] - 0.5 * (t[-1] - t[0] + dt)))
    mean = float((x[-1] - x[half]) / (t[-1] - t[half]))
    target = fraction * mean
    hit = np.nonzero(v >= target)[0]
    if hit.size == 0 or mean <= 0.0:
        return mean, math.nan
    k = int(hit[0])
    if k == 0:
        return mean, float(tc[0])
    a = (target - v[k - 1]) / (v[k] - v[k - 1])
    return mean, float(tc[k - 1] + a * (tc[k] - tc[k - 1]))


def run_cell(frequency_hz: float, phase_lag_pi: float, cfg: SweepConfig) -> Dict[str, float]:
    """Simulate one cell and return its figures."""
    return cell_figures(frequency_hz, phase_lag_pi, simulate(frequency_hz, phase_lag_pi, cfg),
                        cfg.env, cfg.tank_length)


def _cell_task(args):
    i, f, lag, cfg = args
    return i, run_cell(f, lag, cfg)


def pool_context():
    """The multiprocessing context of the sweep's workers (and every pool over its cells):
    fork, which inherits the compiled kernels, unless this process has loaded rclpy, whose
    middleware threads (not visible to Python) a fork would copy mid-lock: then a clean fork
    server, whose workers load the kernels from numba's on-disk cache. (A calibration pool
    forked from the test process after rclpy tests hung its child on a futex.)"""
    return mp.get_context('forkserver' if 'rclpy' in sys.modules else 'fork')


def warm_up(cfg: SweepConfig, frequency_hz: float = 3.0, phase_lag_pi: float = 0.3) -> None:
    """Load (or compile) the kernels a cell of ``cfg`` uses: a run of four control periods.
    The first call in a process takes a few tenths of a second, later ones about 1 ms."""
    run_cell(frequency_hz, phase_lag_pi, replace(cfg, duration=4.0 / cfg.control_rate))


def run_grid(frequencies: Sequence[float], phase_lags_pi: Sequence[float], cfg: SweepConfig,
             workers: Optional[int] = None,
             progress: Optional[Callable[[int, int], None]] = None,
             executor: Optional[Any] = None) -> List[Dict[str, float]]:
    """All cells (frequency-major order); ``workers`` processes (None: all cores; 1: in
    this process) or an ``executor``; ``progress(done, total)`` after each cell."""
    return run_cells([(f, lag) for f in frequencies for lag in phase_lags_pi], cfg, workers,
                     progress, executor)


def run_cells(cells: Sequence[Tuple[float, float]], cfg: SweepConfig,
              workers: Optional[int] = None,
              progress: Optional[Callable[[int, int], None]] = None,
              executor: Optional[Any] = None) -> List[Dict[str, float]]:
    """The figures of the given (frequency Hz, phase lag pi) cells, in their order whatever
    the order they finish in; progress as in :func:`run_grid`. ``executor``: where the cells
    run (tuna_sim.executors; the caller closes it); None: a LocalExecutor of ``workers``
    processes (None: all cores, at most one per cell; 1: this process), its workers forked
    once the compiled kernels are loaded here."""
    from .executors import LocalExecutor
    cells = [(float(f), float(lag)) for f, lag in cells]
    tasks = [(i, f, lag, cfg) for i, (f, lag) in enumerate(cells)]
    results: List[Optional[Dict[str, float]]] = [None] * len(cells)
    own = executor is None
    if own:
        n = max(1, min(workers or mp.cpu_count() or 1, len(cells)))
        executor = LocalExecutor(n, warm=(lambda: warm_up(cfg, *cells[0])) if n > 1 else None)
    cancel = True
    try:
        for done, (i, res) in enumerate(executor.imap_unordered(_cell_task, tasks), 1):
            results[i] = res
            if progress:
                progress(done, len(cells))
        cancel = False
    finally:
        if own:
            executor.close(cancel=cancel)
    return [r for r in results if r is not None]


def progress_bar(stream=sys.stderr, width: int = 30) -> Callable[[int, int], None]:
    """A text progress bar on ``stream`` (stderr)."""
    def show(done: int, total: int) -> None:
        k = int(round(width * done / max(total, 1)))
        stream.write('\r[%s%s] %d/%d cells' % ('#' * k, '.' * (width - k), done, total))
        if done >= total:
            stream.write('\n')
        stream.flush()
    return show


def write_csv(rows: Iterable[Dict[str, float]], path: str) -> None:
    """One row per cell, columns :data:`COLUMNS` (numbers with 6 significant digits)."""
    with open(path, 'w', newline='') as fh:
        w = csv.writer(fh)
        w.writerow(COLUMNS)
        for r in rows:
            w.writerow(['%.6g' % r[c] for c in COLUMNS])


def plot(rows: Sequence[Dict[str, float]], path: str, title: str = '') -> None:
    """Paper-style figure (Fig. 18): speed vs phase lag, one curve per frequency, and the
    speed surface over (frequency, phase lag)."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt
    freqs = sorted({r['frequency_hz'] for r in rows})
    lags = sorted({r['phase_lag_pi'] for r in rows})
    z = np.full((len(freqs), len(lags)), np.nan)
    for r in rows:
        z[freqs.index(r['frequency_hz']), lags.index(r['phase_lag_pi'])] = r['speed_mps']
    fig = plt.figure(figsize=(11, 4.5))
    ax = fig.add_subplot(1, 2, 1)
    for i, f in enumerate(freqs):
        ax.plot(lags, z[i], 'o-', label='%g Hz' % f)
    ax.set_xlabel('phase difference (pi rad)')
    ax.set_ylabel('swimming speed (m/s)')
    ax.legend()
    ax.grid(True, alpha=0.3)
    ax3 = fig.add_subplot(1, 2, 2, projection='3d')
    xx, yy = np.meshgrid(lags, freqs)
    ax3.plot_surface(xx, yy, z, cmap='viridis')
    ax3.set_xlabel('phase difference (pi rad)')
    ax3.set_ylabel('frequency (Hz)')
    ax3.set_zlabel('speed (m/s)')
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
