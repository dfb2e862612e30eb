"""A node SIGKILLed mid-run on the hardware path (`tuna run --backend hbridge` against the board
emulator on a pty, wall time): the coils go off, the launcher stops the rest within 2 s and
names the node.

- a joint controller killed: the bridge's command guard switches its joint off after
  command_timeout; the launcher sees the exit, disarms the bridge and stops the graph, so
  every coil is off (the board's telemetry says so) without the board's watchdog;
- the bridge killed: nothing commands the board any more; its watchdog cuts the coils 0.1 s
  of board time after the last command.

Measured on the board (the emulator's --telemetry-log: the first frame after the kill whose
status says no coil is driving, board time) and on the host (the other nodes' processes gone,
wall time from the kill).
"""

import csv
import os
import signal
import subprocess
import time

from conftest import next_domain
import faultrig
from procs import kill_leftovers, node_pids
import pytest
from tuna_sim.emulator import control

STOP_S = 2.0


def _alive(pid):
    try:
        with open(f'/proc/{pid}/stat') as f:
            return f.read().split(')')[-1].split()[0] != 'Z'
    except OSError:
        return False


def _kill_mid_run(tmp_path, victim):
    emu = faultrig.Emulator(str(tmp_path / 'emu'))
    runs = tmp_path / 'runs'
    domain = next_domain()
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST', ROS_DOMAIN_ID=str(domain))
    run = subprocess.Popen([faultrig.TUNA, 'run', '--backend', 'hbridge', '--port', emu.link,
                            '--duration', '120', '--name', 'kill', '--runs-dir', str(runs),
                            '--domain-id', str(domain), '--no-status'],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    run_dir = str(runs / 'kill')
    try:
        end = time.monotonic() + 120
        while not control(emu.ctl, 'status')['coils_enabled']:   # the graph drives
            assert run.poll() is None and time.monotonic() < end, 'the graph never drove'
            time.sleep(0.02)
        pids = node_pids(run_dir)
        assert victim in pids, f'no process named {victim}: {sorted(pids)}'
        before = control(emu.ctl, 'status')
        t_kill = time.monotonic()
        os.kill(pids[victim], signal.SIGKILL)
        board_kill = control(emu.ctl, 'status')['t']
        others = [pid for name, pid in pids.items() if name != victim]
        while any(_alive(p) for p in others) and time.monotonic() - t_kill < 30:
            time.sleep(0.01)
        stopped = time.monotonic() - t_kill
        out, err = run.communicate(timeout=60)
        after = control(emu.ctl, 'status')
    finally:
        if run.poll() is None:
            run.kill()
            run.wait()
        left = kill_leftovers(run_dir)
        emu.stop()
    assert not left, f'nodes left running after the launcher ended: {left}'
    with open(emu.log, encoding='utf-8') as f:
        rows = [(int(r['t_us']) * 1e-6, int(r['status'])) for r in csv.DictReader(f)]
    off = [t for t, s in rows if t >= before['t'] and not s & 1]
    print(f'\n{victim} SIGKILLed at board time {before["t"]:.3f}-{board_kill:.3f} s: the '
          f'other nodes gone {stopped:.3f} s after (wall); the first telemetry with no coil '
          f'driving at board time {off[0] if off else None}; launcher exit {run.returncode}; '
          f'board trips {after["trip_log"]}')
    return dict(stopped=stopped, err=err, code=run.returncode, before=before, after=after,
                off=off, board_kill=board_kill)


def test_a_joint_controller_killed_stops_the_graph_and_the_coils(tmp_path):
    r = _kill_mid_run(tmp_path, 'joint2_controller')
    assert r['code'] == 1 and 'node joint2_controller exited with code -9' in r['err'], r['err']
    assert r['stopped'] < STOP_S
    # Coils off at the board, by the bridge (no watchdog trip during the run).
    assert r['off'] and not r['after']['coils_enabled'] and r['after']['applied_voltages'] \
        == [0.0] * 3
    assert r['after']['trip_log'] == r['before']['trip_log']
    print(f'coils off {r["off"][0] - r["board_kill"]:.3f} s of board time after the kill')
    assert r['off'][0] - r['board_kill'] < STOP_S


def test_the_bridge_killed_trips_the_board_watchdog_and_stops_the_graph(tmp_path):
    r = _kill_mid_run(tmp_path, 'hbridge')
    assert r['code'] == 1 and 'node hbridge exited with code -9' in r['err'], r['err']
    assert r['stopped'] < STOP_S
    # Coils off at the board within 0.1 s of board time of the kill (plus a telemetry
    # period): by its watchdog, 0.1 s after the last command, when they were on at the kill
    # (on a busy host the bridge's own guard may have switched them off just before).
    new = [tr for tr in r['after']['trip_log'] if tr not in r['before']['trip_log']]
    assert len(new) <= 1, new
    for last, cut in new:
        assert cut - last == pytest.approx(0.1, abs=0.0015) and last <= r['board_kill'] + 0.002
    assert r['off'] and r['off'][0] - r['board_kill'] <= 0.1 + 0.011, (r['off'][:1], new)
    assert not r['after']['coils_enabled']
