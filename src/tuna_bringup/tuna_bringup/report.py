"""`tuna report RUN`: a Markdown report with plots of a recorded run.

Everything comes from the run folder: config.yaml (what was commanded) and the recording (what
happened). Plots: joint angles against their references, forward speed, coil voltages, and
the controllers' swing estimates.
"""

import os
from typing import Any, Dict

import numpy as np
import yaml

from .bagfile import resolve_path
from .summary import format_summary, load_run, RunData, summarize


def _plots(d: RunData, cfg: Dict[str, Any], out_dir: str) -> Dict[str, str]:
    import matplotlib
    matplotlib.use('Agg')  # files only, no display
    import matplotlib.pyplot as plt

    files = {}
    n = len(d.joint_names)
    if n:
        t_end = d.joint_t[-1] if d.joint_t.size else 0.0
        window = d.joint_t >= t_end - 2.0
        fig, axes = plt.subplots(n, 1, figsize=(8, 2.2 * n), sharex=True)
        for i, ax in enumerate(np.atleast_1d(axes)):
            j = i + 1
            ax.plot(d.joint_t[window], d.joint_pos[window, i], label='measured')
            rw = d.ref_t[j] >= t_end - 2.0
            ax.plot(d.ref_t[j][rw], d.ref_angle[j][rw], '--', label='CPG reference')
            ax.set_ylabel(f'joint {j} (rad)')
            ax.grid(True, alpha=0.3)
        np.atleast_1d(axes)[0].legend(loc='upper right')
        np.atleast_1d(axes)[-1].set_xlabel('time (s)')
        fig.suptitle('Joint angles, last 2 s')
        fig.tight_layout()
        files['joints'] = 'joints.png'
        fig.savefig(os.path.join(out_dir, files['joints']), dpi=90)
        plt.close(fig)
    if d.odom_t.size > 1:
        fig, ax = plt.subplots(figsize=(8, 3))
        ax.plot(d.odom_t, d.odom_vx, lw=0.8, label='head forward velocity (base_link x)')
        dist = np.hypot(d.odom_xy[:, 0] - d.odom_xy[0, 0], d.odom_xy[:, 1] - d.odom_xy[0, 1])
        k = max(1, int(round(1.0 / max(np.median(np.diff(d.odom_t)), 1e-6))))
        if dist.size > k:
            sp = (dist[k:] - dist[:-k]) / (d.odom_t[k:] - d.odom_t[:-k])
            ax.plot(d.odom_t[k:], sp, lw=2, label='speed over the last 1 s')
        ax.set_xlabel('time (s)')
        ax.set_ylabel('m/s')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper left')
        fig.tight_layout()
        files['speed'] = 'speed.png'
        fig.savefig(os.path.join(out_dir, files['speed']), dpi=90)
        plt.close(fig)
    if d.coil_t and any(v.size for v in d.coil_v.values()):
        fig, ax = plt.subplots(figsize=(8, 3))
        for j, v in d.coil_v.items():
            ax.plot(d.coil_t[j], v, lw=0.6, label=f'joint {j}')
        bus = float(cfg['sim']['bus_voltage'])
        ax.axhline(bus, color='k', lw=0.5)
        ax.axhline(-bus, color='k', lw=0.5)
        ax.set_xlabel('time (s)')
        ax.set_ylabel('coil voltage (V)')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper right')
        fig.tight_layout()
        files['coils'] = 'coils.png'
        fig.savefig(os.path.join(out_dir, files['coils']), dpi=90)
        plt.close(fig)
    if any(d.estimates.values()):
        fig, ax = plt.subplots(figsize=(8, 3))
        for j, ests in d.estimates.items():
            if ests:
                t = [e.header.stamp.sec + e.header.stamp.nanosec * 1e-9 for e in ests]
                ax.plot(t, [e.amplitude for e in ests], 'o-', ms=3, label=f'joint {j}')
                ax.axhline(float(cfg['gait']['amplitudes'][j - 1]), ls=':', lw=0.8)
        ax.set_xlabel('time (s)')
        ax.set_ylabel('estimated amplitude (rad)')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='lower right')
        fig.tight_layout()
        files['estimates'] = 'estimates.png'
        fig.savefig(os.path.join(out_dir, files['estimates']), dpi=90)
        plt.close(fig)
    return files


def make_report(run_dir: str, out_dir: str = '') -> str:
    """Write report.md (and its PNG plots) for a run folder; returns the report's path."""
    mcap = resolve_path(run_dir)
    folder = run_dir if os.path.isdir(run_dir) else os.path.dirname(mcap)
    cfg_path = os.path.join(folder, 'config.yaml')
    if not os.path.isfile(cfg_path):
        raise ValueError(f'{folder} has no config.yaml: not a run folder of tuna run')
    with open(cfg_path, encoding='utf-8') as f:
        cfg = yaml.safe_load(f)
    out_dir = out_dir or folder
    os.makedirs(out_dir, exist_ok=True)
    data = load_run(mcap, cfg.get('namespace', '/tuna'))
    summary = summarize(mcap, cfg, data=data)
    plots = _plots(data, cfg, out_dir)
    g, s = cfg['gait'], cfg['sim']
    lines = [
        f'# Run {cfg.get("name", os.path.basename(folder))}', '',
        f'Gait: {g["frequency"]} Hz, phase lag {g["phase_lag_pi"]} pi, amplitudes '
        f'{g["amplitudes"]} rad, offsets {g["offsets"]} rad, {g["drive_mode"]} drive. '
        f'Simulator: {s["joints"]} joints, {s["env"]}, {s["bus_voltage"]} V bus, '
        f'{s["timing"]}. Controller: {cfg["controller"]["mode"]} '
        f'({cfg["controller"]["estimator"]} estimator). Duration {cfg["duration"]} s, '
        f'seed {cfg["seed"]}.', '',
        '```', format_summary(summary).strip('\n'), '```', '']
    titles = {'joints': 'Joint angles', 'speed': 'Speed', 'coils': 'Coil voltages',
              'estimates': 'Swing estimates'}
    for key, fname in plots.items():
        lines += [f'## {titles[key]}', '', f'![{titles[key]}]({fname})', '']
    path = os.path.join(out_dir, 'report.md')
    with open(path, 'w', encoding='utf-8') as f:
        f.write('\n'.join(lines))
    return path
