"""Scripted faults (emulator --faults) through the pty, on wall time, and what the user gets.

The board emulator runs a campaign counted from the first coil enabled; the bridge is its own
process (armed at start, re-arming 0.5 s after a fault); a graph node commands every coil at
6 V at 100 Hz and listens to what the bridge publishes. Per fault:

- stall 0.3 s (the firmware freezes, link silent): the board's watchdog cuts the coils 0.1 s
  after the last command it took (emulator trip_log, board time); the bridge learns it from
  the first frame after the stall (coil_state: coils off, watchdog), disarms, re-arms;
- reset (the board reboots: new session, clock from 0, configuration lost, the link stays):
  the bridge sees the new session, disarms, configures the board again and re-arms; the
  board's coils are off from the reboot until then;
- brown-out to 3 V for 0.6 s: the battery topic reports 3 V, the bridges put out 3 V of the
  6 V commanded (emulator applied_voltages), 13.5 V and 6 V again after;
- unplug 0.5 s: the watchdog cuts the coils 0.1 s after the last command, the bridge reopens
  the port, handshakes and re-arms.

No joint state published is anything but a telemetry frame the board sent (--telemetry-log).
The gait's recovery from each fault is measured over the whole graph by bench/bench_faults.py
(on a shared 2-core machine, wall-time gait figures are a benchmark, not a test).
"""

import csv
import os
import subprocess
import sys
import time

from conftest import next_domain
import faultrig
import numpy as np
import pytest
from sensor_msgs.msg import JointState
from test_lifecycle_graph import Rig
from tuna_common import qos
from tuna_msgs.msg import CoilCommand
from tuna_sim.emulator import control

VOLTS = 6.0
SAG = 3.0
WATCHDOG = 0.1
TICK = 0.001
# Each waits for the coils to be on (a busy host's own silence trips the watchdog too, and
# the bridge then stays disarmed for 0.5 s).
FAULTS = [dict(at=1.0, fault='stall', seconds=0.3, enabled=True),
          dict(at=3.0, fault='reset', enabled=True),
          dict(at=5.0, fault='brownout', volts=SAG, seconds=0.6, enabled=True),
          dict(at=7.0, fault='unplug', seconds=0.5, enabled=True)]


class CampaignRig(Rig):
    def __init__(self, domain):
        super().__init__(domain)
        self.js = []
        self.node.create_subscription(JointState, 'joint_states', self.js.append, qos.SENSOR)

    def coil_msgs(self):
        return [m for _, m in self.coil]

    def _command(self):
        for i, pub in enumerate(self.pubs, 1):
            m = CoilCommand(joint_index=i, voltage=VOLTS, enable=True)
            m.header.stamp = self.node.get_clock().now().to_msg()
            pub.publish(m)


def stamp(m):
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def test_scripted_faults_cut_the_coils_and_the_bridge_recovers(tmp_path):
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    emu = faultrig.Emulator(str(tmp_path), FAULTS)
    bridge = subprocess_bridge(emu.link, env, tmp_path / 'bridge.log')
    rig = CampaignRig(domain)
    samples = []   # emulator status polled meanwhile (for the brown-out's applied voltage)
    try:
        end = time.monotonic() + 60
        while time.monotonic() < end:
            rig.spin(0.05)
            st = control(emu.ctl, 'status')
            if st['bus_voltage'] < 13.5:
                samples.append(st)
            if len(st['fault_log']) == len(FAULTS) and st['connected'] and \
                    st['coils_enabled'] and time.monotonic() > last_fault_wall(st) + 1.5:
                break
        st = control(emu.ctl, 'status')
    finally:
        rig.close()
        bridge.terminate()
        bridge.wait(timeout=10)
        emu.stop()
    log = open(tmp_path / 'bridge.log', encoding='utf-8').read()
    assert len(st['fault_log']) == len(FAULTS), st['fault_log']
    # fault_log: emulator time, host wall time (time.time), command; the rig's arrival times
    # are monotonic: convert.
    off = time.monotonic() - time.time()
    at = {cmd.split()[0]: (t_emu, wall + off, wall) for t_emu, wall, cmd in st['fault_log']}
    trips = st['trip_log']
    print(f'\nfaults {st["fault_log"]}\ntrips (emulator time: last command, cut) {trips}')

    # The stall and the unplug: one watchdog trip each, 0.1 s of board time after the last
    # command, while the link was silent.
    for kind, seconds in (('stall', 0.3), ('unplug', 0.5)):
        t_emu = at[kind][0]
        mine = [tr for tr in trips if t_emu <= tr[1] <= t_emu + seconds]
        assert len(mine) == 1, (kind, trips)
        last, cut = mine[0]
        assert WATCHDOG - 1e-6 <= cut - last <= WATCHDOG + TICK + 1e-6, (kind, mine)
        assert last <= t_emu + TICK   # the last command came before the silence
        print(f'{kind}: the board cut the coils {cut - last:.4f} s after the last command')
    # The board's first frame after the cut (the first after the stall: a frozen firmware
    # makes none) says watchdog, whether or not the commands queued during the stall have
    # driven the coils again already; the bridge disarmed for it.
    cut = [tr for tr in trips if tr[1] >= at['stall'][0]][0][1]
    with open(emu.log, encoding='utf-8') as f:
        first = [int(r['status']) for r in csv.DictReader(f) if int(r['t_us']) * 1e-6 > cut][0]
    assert first & 2, first
    assert 'disarmed: the board reports watchdog' in log, log

    # Reset: a new session; the bridge configured it again (no HELLO: the link stayed; the
    # board's counters are since its reboot, the unplug's reconnect adds a HELLO and a CONFIG)
    # and armed again.
    assert st['resets'] == 1 and st['configs'] == 2 and st['hellos'] >= 1, st
    assert 'the board restarted (new session' in log, log[-3000:]
    # After the reboot: the new board takes the commands already on their way (it needs no
    # CONFIG to drive a coil) until the bridge's disarm reaches it, then off, then on again
    # once re-armed, the rearm delay (0.5 s) after the disarm.
    t_reset = at['reset'][2]
    after = [(stamp(m), m.coils_enabled) for m in rig.coil_msgs()
             if t_reset < stamp(m) < t_reset + 10.0]
    off = [t for t, on in after if not on]
    assert off, 'the coils were never off after the reset'
    on_again = [t for t, on in after if on and t > off[0]]
    assert on_again, 'the coils never came back after the reset'
    still_on = [t for t, on in after if on and t < off[0]]
    print(f'reset: coils on in {len(still_on)} frames after the reboot (commands in flight), '
          f'off {off[0] - t_reset:.3f} s after it, on again {on_again[0] - t_reset:.3f} s '
          'after it (stamps; rearm delay 0.5 s)')
    # A board fresh from its reboot takes the commands already on their way before the
    # bridge's disarm reaches it (docs/status.md: the open gap; no CONFIG needed to drive):
    # coils on again within moments of the reboot, then off, then on after the rearm delay.
    in_flight = [t for t in on_again if t - off[0] <= 0.4]
    assert all(t - t_reset < 0.3 for t in in_flight), (t_reset, in_flight[-1])
    assert any(t - off[0] > 0.4 for t in on_again), 'not re-armed after the rearm delay'
    # Brown-out: the bus reported and felt.
    sag = [b.voltage for b in rig.battery if abs(b.voltage - SAG) < 1e-6]
    assert sag, 'the battery never reported the brown-out'
    felt = [s['applied_voltages'] for s in samples if s['coils_enabled']]
    assert felt and all(v == pytest.approx([SAG] * 3) for v in felt), samples
    assert rig.battery[-1].voltage == pytest.approx(13.5)
    print(f'brownout: {len(sag)} battery messages at {SAG} V; applied {felt[0]} V while '
          f'{VOLTS} V was commanded')
    # Unplug: reconnected, re-armed, coils on at 6 V again at the end.
    assert st['unplugs'] == 1 and st['coils_enabled']
    assert st['applied_voltages'] == pytest.approx([VOLTS] * 3)
    assert 'armed again after: link lost' in log and 'armed again after: the board reports ' \
        'watchdog' in log and 'armed again after: the board restarted' in log, log[-3000:]
    # Nothing published that the board did not send.
    sent = faultrig.sent_counts(emu.log)
    counts = [tuple(int(round(q / faultrig.RES)) + 2048 for q in m.position) for m in rig.js]
    assert len(counts) > 300 and all(c in sent for c in counts)


def last_fault_wall(st):
    return st['fault_log'][-1][1] + time.monotonic() - time.time()


def subprocess_bridge(link, env, log_path):
    return subprocess.Popen(
        [sys.executable, '-m', 'tuna_joint_control.hbridge_node', '--ros-args',
         '-r', '__ns:=/tuna', '-p', f'port:={link}', '-p', 'initial_state:=active',
         '-p', 'rearm_after_fault:=true'],
        env=env, stdout=open(log_path, 'w'), stderr=subprocess.STDOUT)


def test_a_brownout_in_lockstep_dips_the_gait_and_it_recovers(tmp_path):
    """The default gait and closed loop over a lockstep board (deterministic: board time is
    the recording's time) with the bus at 2 V for 0.5 s from t = 3 s: the physics feels it
    (the swing falls by more than 5 %) and the gait is back within 5 % of its level of the
    second before, held for 1 s, within 1 s of the sag's end."""
    from tuna_sim.fault_analysis import amplitude_track, pre_fault_level, recovery_time
    emu = faultrig.Emulator(str(tmp_path / 'emu'),
                            [dict(at=3.0, fault='brownout', volts=2.0, seconds=0.5)], None,
                            '--timing', 'lockstep', origin='boot')
    try:
        p, run_dir = faultrig.tuna_run(tmp_path / 'runs', 'sag', emu.link, 7.0, next_domain(),
                                       '--timing', 'lockstep')
        st = control(emu.ctl, 'status')
    finally:
        emu.stop()
    assert p.returncode == 0, p.stderr[-2000:]
    assert st['fault_log'][0][0] == 3.0 and st['brownouts'] == 1
    js, _, bat, _, _ = faultrig.load_recording(run_dir)
    ends, amps = amplitude_track(js[:, 0], js[:, 1:], faultrig.FREQ, step=0.01)
    level = pre_fault_level(ends, amps, 3.0)
    during = amps[(ends > 3.3) & (ends <= 3.5)].min(axis=0)
    rec = recovery_time(ends, amps, level, 3.5)
    sag = bat[(bat[:, 0] > 3.0) & (bat[:, 0] <= 3.5), 1]   # the sample of 3.0 s: before
    print(f'\nlockstep brown-out 2 V for 0.5 s: amplitudes {np.round(level, 4)} rad before, '
          f'lowest {np.round(during, 4)} during; back within 5 % {rec} s after its end; '
          f'battery {sorted(set(np.round(sag, 3)))} V during')
    assert len(sag) and np.all(sag == 2.0)
    assert np.any(during < 0.95 * level), (during, level)
    # Measured: 0.259 / 0.259 / 0.120 rad before, down to 0.058 / 0.123 / 0.087, back 0.40 s
    # after the sag's end (the same every run: lockstep).
    assert rec is not None and rec < 1.0
