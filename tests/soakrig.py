"""A soak over the board emulator on wall time: every process's RSS, open fds and CPU, the
recording's size and the link's counters, sampled while `tuna run --backend hbridge` runs with
a repeating fault campaign (emulator --faults, repeat, times from the emulator's start). Used
by bench/bench_soak.py (an hour by default) and tests/test_soak.py (two minutes).

Sampled from /proc (tests/procs.py). Growth per hour is the least-squares slope over the
samples after the warm-up, times 3600.
"""

import os
import subprocess
import time

import numpy as np

import faultrig
from procs import finish, kill_leftovers, node_pids, proc_sample  # noqa: F401 (the rig's API)
from tuna_sim.emulator import control

CAMPAIGN = [dict(at=5.0, fault='stall', seconds=0.3), dict(at=12.0, fault='reset'),
            dict(at=19.0, fault='brownout', volts=4.0, seconds=1.0),
            dict(at=26.0, fault='unplug', seconds=0.5),
            dict(at=33.0, fault='corrupt', rate=0.01, seconds=2.0),
            dict(at=40.0, fault='drop', rate=0.05, seconds=1.0)]
REPEAT_S = 45.0


def per_hour(t, y):
    """Least-squares slope of y over t (s), per hour."""
    t, y = np.asarray(t, dtype=float), np.asarray(y, dtype=float)
    if len(t) < 2 or np.ptp(t) <= 0:
        return float('nan')
    return float(np.polyfit(t, y, 1)[0] * 3600.0)


def soak(folder, duration, period=5.0, domain=None, faults=CAMPAIGN, repeat=REPEAT_S):
    """Run the graph for ``duration`` s of wall time over the emulator with the campaign
    repeating; sample every ``period`` s. Returns dict(samples={name: [(t, rss, fds, cpu)]},
    recording=[(t, bytes)], link=[(t, emulator status)], code, stderr, run_dir); the samples
    go on until the launcher exits (report() keeps those of the run).
    """
    from conftest import next_domain
    domain = domain or next_domain()
    # Times from the emulator's start: the campaign runs whether or not the graph drives.
    emu = faultrig.Emulator(os.path.join(folder, 'emu'), faults, repeat, origin='boot')
    runs = os.path.join(folder, 'runs')
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    run = subprocess.Popen([faultrig.TUNA, 'run', '--backend', 'hbridge', '--port', emu.link,
                            '--duration', str(duration), '--name', 'soak', '--runs-dir', runs,
                            '--domain-id', str(domain), '--no-status'],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    run_dir = os.path.join(runs, 'soak')
    samples, recording, link = {}, [], []
    t0 = time.monotonic()
    err = ''
    try:
        pids = {}
        while run.poll() is None:
            t = time.monotonic() - t0
            found = node_pids(run_dir)
            if found:
                pids.update(found)
                pids['launcher'], pids['emulator'] = run.pid, emu.proc.pid
            for name, pid in pids.items():
                s = proc_sample(pid)
                if s is not None:
                    samples.setdefault(name, []).append((t, *s))
            size = sum(os.path.getsize(os.path.join(run_dir, f)) for f in os.listdir(run_dir)
                       if f.endswith('.mcap')) if os.path.isdir(run_dir) else 0
            recording.append((t, size))
            try:
                link.append((t, control(emu.ctl, 'status')))
            except OSError:
                pass
            end = time.monotonic() + period
            while run.poll() is None and time.monotonic() < end:
                time.sleep(0.1)
        _, err = run.communicate(timeout=60)
    finally:
        finish(run, run_dir)
        emu.stop()
    return dict(samples=samples, recording=recording, link=link, code=run.returncode,
                stderr=err, run_dir=run_dir, emulator_log=emu.log)


def report(result, warmup):
    """Per process its figures after the warm-up (s), and the recording's and the link's."""
    rows = {}
    # The run's time: until its nodes are gone (the launcher then reads the recording for
    # its summary, which is not the run).
    nodes = [s[-1][0] for n, s in result['samples'].items() if n not in ('launcher', 'emulator')]
    t_end = max(nodes) if nodes else float('inf')
    for name, s in sorted(result['samples'].items()):
        a = np.array(s, dtype=float)
        a = a[(a[:, 0] >= warmup) & (a[:, 0] <= t_end)]
        if len(a) < 2:
            continue
        t = a[:, 0]
        rows[name] = dict(
            rss0_mb=a[0, 1] / 1e6, rss1_mb=a[-1, 1] / 1e6, rss_max_mb=a[:, 1].max() / 1e6,
            rss_mb_per_h=per_hour(t, a[:, 1] / 1e6), fds0=int(a[0, 2]), fds1=int(a[-1, 2]),
            fds_max=int(a[:, 2].max()), fds_per_h=per_hour(t, a[:, 2]),
            cpu_pct=100.0 * (a[-1, 3] - a[0, 3]) / (t[-1] - t[0]))
    rec = np.array(result['recording'], dtype=float)
    rec = rec[(rec[:, 0] >= warmup) & (rec[:, 0] <= t_end)]
    link = [(t, st) for t, st in result['link'] if warmup <= t <= t_end]
    out = dict(processes=rows,
               recording_mb_per_h=per_hour(rec[:, 0], rec[:, 1] / 1e6) if len(rec) > 1
               else float('nan'),
               recording_mb=rec[-1, 1] / 1e6 if len(rec) else float('nan'))
    if link:
        first, last = link[0][1], link[-1][1]
        out['link'] = dict(faults=len(last['fault_log']), trips=len(last['trip_log']),
                           resets=last['resets'], unplugs=last['unplugs'],
                           bytes_corrupted=last['bytes_corrupted'],
                           chunks_dropped=last['chunks_dropped'],
                           telemetry_per_s=(last['telemetry_sent'] - first['telemetry_sent'])
                           / max(link[-1][0] - link[0][0], 1e-9)
                           if last['resets'] == first['resets'] else None)
    return out


def lines(rep):
    out = ['process              RSS MB (start end max)  MB/h    fds (start end max)  fds/h'
           '   CPU %']
    for name, r in rep['processes'].items():
        out.append(f'{name:20s} {r["rss0_mb"]:6.1f} {r["rss1_mb"]:6.1f} {r["rss_max_mb"]:6.1f}'
                   f'  {r["rss_mb_per_h"]:+7.2f}  {r["fds0"]:5d} {r["fds1"]:5d} '
                   f'{r["fds_max"]:5d}  {r["fds_per_h"]:+7.1f}  {r["cpu_pct"]:6.1f}')
    out.append(f'recording {rep["recording_mb"]:.2f} MB, {rep["recording_mb_per_h"]:.1f} MB/h')
    if 'link' in rep:
        out.append('link: ' + ', '.join(f'{k} {v if not isinstance(v, float) else round(v, 1)}'
                                        for k, v in rep['link'].items()))
    return out
