"""What the live view costs the lockstep graph: the same run without and with --view.

Three variants of `tuna run` (the default gait, lockstep), in rounds so that the load of a
shared machine falls on all of them alike:

- plain:   no view;
- view:    --view, no client connected;
- client:  --view and a WebSocket client (in this process) subscribed to every channel,
           reading every message, as a Foxglove window showing everything would.

Lockstep wall time = simulated duration / the simulator's real-time factor (its own count from
sim/start to the end, in the run summary): the part of the run the view could slow down.
Also CPU times: of every process of the run, of the view process from the first /clock on
(the lockstep part; its last log line), and of the client. Prints per-run figures, the
medians and the ratios to plain, all measured in this one run.

    TUNA_DEV=1 scripts/with-env python bench/bench_view.py [--duration 10] [--rounds 3]
"""

import argparse
import asyncio
import os
import re
import resource
import socket
import statistics
import subprocess
import sys
import tempfile
import time

import websockets
import yaml

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TUNA = os.path.join(ROOT, 'tuna')
VARIANTS = ('plain', 'view', 'client')


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


async def watch_everything(port: int, proc: subprocess.Popen) -> int:
    """Subscribe to every channel as it appears; count messages until the server goes."""
    from tuna_bringup.view_client import ViewClient
    client = await ViewClient.connect(f'ws://127.0.0.1:{port}', timeout=120)
    count = 0
    try:
        while True:
            try:
                m = await client.recv(timeout=0.5)
            except asyncio.TimeoutError:
                m = None
                if proc.poll() is not None:
                    break
            await client.subscribe_all()
            count += m is not None
    except websockets.ConnectionClosed:
        pass
    return count


def one_run(variant: str, index: int, duration: float, folder: str, domain: int) -> dict:
    name = f'{variant}-{index}'
    cmd = [TUNA, 'run', '--duration', str(duration), '--name', name, '--runs-dir', folder,
           '--domain-id', str(domain), '--no-status']
    port = free_port()
    if variant != 'plain':
        cmd += ['--view', '--view-port', str(port)]
    t0 = time.monotonic()
    children0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    received = asyncio.run(watch_everything(port, proc)) if variant == 'client' else 0
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    out = proc.communicate()[0]
    wall = time.monotonic() - t0
    children1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    view_cpu = None
    if variant != 'plain':
        with open(os.path.join(folder, name, 'logs', 'view.log'), encoding='utf-8') as f:
            m = re.search(r'view: \d+ messages on \d+ topics, [0-9.]+ s CPU \(([0-9.]+) s since',
                          f.read())
        view_cpu = float(m.group(1)) if m else None
    if proc.returncode != 0:
        sys.exit(f'{name} failed:\n{out[-2000:]}')
    with open(os.path.join(folder, name, 'summary.yaml'), encoding='utf-8') as f:
        s = yaml.safe_load(f)
    return {'variant': variant, 'wall_s': wall, 'rtf': s['sim_real_time_factor'],
            'lockstep_s': s['sim_duration_s'] / s['sim_real_time_factor'],
            'received': received, 'recorded': sum(s['counts'].values()), 'view_cpu': view_cpu,
            # Every process of the run (each waited for by its parent): launcher and nodes.
            'run_cpu': (children1.ru_utime + children1.ru_stime - children0.ru_utime
                        - children0.ru_stime),
            'client_cpu': (cpu1.ru_utime + cpu1.ru_stime - cpu0.ru_utime - cpu0.ru_stime
                           if variant == 'client' else None)}


def _num(x) -> str:
    return '' if x is None else f'{x:.2f}'


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    ap.add_argument('--duration', type=float, default=10.0, help='simulated s per run')
    ap.add_argument('--rounds', type=int, default=3, help='runs of each variant')
    a = ap.parse_args()
    folder = tempfile.mkdtemp(prefix='bench-view-')
    domain0 = 120 + os.getpid() % 20 * 3
    runs = []
    print(f'{a.rounds} rounds of {", ".join(VARIANTS)}; {a.duration:g} s simulated each; '
          f'{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f}')
    print(f'{"run":10s} {"lockstep s":>10s} {"RTF":>6s} {"wall s":>7s} {"run CPU s":>9s} '
          f'{"view CPU s":>10s} '
          f'{"client CPU s":>12s} {"client msgs":>16s}')
    for r in range(a.rounds):
        # Rotate the order each round: no variant always runs first or last.
        order = VARIANTS[r % 3:] + VARIANTS[:r % 3]
        for k, variant in enumerate(order):
            res = one_run(variant, r, a.duration, folder, domain0 + k)
            res['self'] = res
            runs.append(res)
            got = f'{res["received"]} / {res["recorded"]}' if res['received'] else ''
            print(f'{variant + "-" + str(r):10s} {res["lockstep_s"]:10.2f} {res["rtf"]:6.3f} '
                  f'{res["wall_s"]:7.1f} {res["run_cpu"]:9.2f} {_num(res["view_cpu"]):>10s} '
                  f'{_num(res["client_cpu"]):>12s} {got:>16s}', flush=True)

    def of(key, v):
        return [x[key] for x in runs if x['variant'] == v]

    # The machine is shared: medians over the runs, and the median of each round's own ratio
    # (its three runs ran back to back, under much the same load).
    lock = {v: statistics.median(of('lockstep_s', v)) for v in VARIANTS}
    wall = {v: statistics.median(of('wall_s', v)) for v in VARIANTS}
    cpu = {v: statistics.median(of('run_cpu', v)) for v in VARIANTS}
    print('median lockstep wall time: ' + ', '.join(f'{v} {lock[v]:.2f} s' for v in VARIANTS)
          + '; total wall time: ' + ', '.join(f'{v} {wall[v]:.1f} s' for v in VARIANTS)
          + '; run CPU: ' + ', '.join(f'{v} {cpu[v]:.1f} s' for v in VARIANTS))
    for v in VARIANTS[1:]:
        paired = [x['lockstep_s'] / y['lockstep_s'] for x, y in
                  zip(of('self', v), of('self', 'plain'))]
        print(f'lockstep ratio {v} / plain: of the medians {lock[v] / lock["plain"]:.3f}; '
              f'per round {", ".join(f"{r:.2f}" for r in paired)}, median '
              f'{statistics.median(paired):.3f}; total wall {wall[v] / wall["plain"]:.3f}; '
              f'run CPU {cpu[v] / cpu["plain"]:.3f}')
    print(f'load average at the end {os.getloadavg()[0]:.1f}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())
