"""Operating the fish live (issue 14, 1-2): an open-ended run, commands to it from another
process (tuna gait, tuna heading, tuna stop), and scripted experiments (schedule:), through
the real launcher and real rclpy processes, read back from the recordings."""

import os
import subprocess
import time

from conftest import next_domain, ROOT, tuna
import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from tuna_bringup.analysis import estimate_frequency
from tuna_bringup.bagfile import RecordingReader
from tuna_msgs.msg import ActiveGait, CoilCommand, JointReference
import yaml


def _stamp(m) -> float:
    return m.header.stamp.sec + m.header.stamp.nanosec * 1e-9


def _decoded(path, topic, cls):
    return [deserialize_message(m.data, cls) for m in RecordingReader(path).messages([topic])]


def _by_topic(path):
    out = {}
    for m in RecordingReader(path).messages():
        out.setdefault(m.topic, []).append(bytes(m.data))
    return out


def _nodes_left(run_dir):
    return subprocess.run(['pgrep', '-f', f'params-file {run_dir}'],
                          capture_output=True).stdout


@pytest.fixture(scope='module')
def live_run(runs_dir):
    """`tuna run --duration 0`, changed from outside while it swims, then `tuna stop`: the
    commands' outputs and the run folder. The waits between the commands are in simulated
    time, read with `tuna topic echo /clock` (a lockstep graph on a loaded CI machine had
    reached only 0.63 s after 3 s of wall time; realtime on a loaded machine servoes worse)."""
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    run_dir = os.path.join(runs_dir, 'live')
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '0', '--name', 'live',
         '--runs-dir', str(runs_dir), '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    out = {}
    live = ('--domain-id', domain, '--timeout', 20)

    def sim_time() -> float:
        p = tuna('topic', 'echo', '/clock', '--once', *live, check=False, env=env)
        c = yaml.safe_load(p.stdout.split('---')[0]) if p.returncode == 0 else None
        return c['clock']['sec'] + c['clock']['nanosec'] * 1e-9 if c else -1.0

    def wait_until(t: float) -> None:
        deadline = time.time() + 180
        while sim_time() < t:
            assert time.time() < deadline and proc.poll() is None, f'the run did not reach {t} s'
            time.sleep(0.2)

    try:
        wait_until(1.5)   # the recording exists long before the start
        out['gait'] = tuna('gait', '--frequency', 2.0, *live, check=False, env=env)
        changed = sim_time()
        # Refusals: the cpg's own check of the merged gait, and a parameter's range.
        out['offset'] = tuna('gait', '--offsets', '0.4,0,0', *live, check=False, env=env)
        out['range'] = tuna('gait', '--frequency', 9, *live, check=False, env=env)
        wait_until(changed + 4.0)
        out['heading'] = tuna('heading', 0.2, *live, check=False, env=env)
        wait_until(sim_time() + 2.0)
        out['stop'] = tuna('stop', *live, check=False, env=env, timeout=180)
        out['run'] = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    return proc.returncode, out, run_dir


def test_a_live_gait_change_is_accepted_and_refusals_say_why(live_run):
    _, out, _ = live_run
    assert out['gait'].returncode == 0, out['gait'].stdout + out['gait'].stderr
    assert out['gait'].stdout.startswith('accepted by the cpg: 2 Hz, phase lag 0.3 pi')
    assert out['offset'].returncode == 1
    assert out['offset'].stdout.strip() == (
        'refused by the cpg: joint 1: |offset| + amplitude = 0.66 exceeds joint limit 0.6 rad')
    assert out['range'].returncode == 1 and 'refused by the cpg: ' in out['range'].stdout
    assert 'frequency' in out['range'].stdout
    assert out['heading'].returncode == 0, out['heading'].stdout + out['heading'].stderr
    assert 'heading +0.200 rad held' in out['heading'].stdout
    assert 'amplitudes 0.26,0.26,0.12' in out['heading'].stdout   # the gait stayed


def test_tuna_stop_leaves_a_closed_recording_and_a_summary(live_run):
    code, out, run_dir = live_run
    assert out['stop'].returncode == 0, out['stop'].stdout + out['stop'].stderr
    assert out['stop'].stdout.splitlines()[-1] == 'the run has stopped'
    assert code == 0, out['run'][1]
    assert 'stop requested (tuna stop)' in out['run'][1]
    assert 'tuna run summary' in out['run'][0] and 'ended             by tuna stop' in out[
        'run'][0]
    info = tuna('info', run_dir).stdout
    assert 'Closed:           yes' in info
    s = yaml.safe_load(open(os.path.join(run_dir, 'summary.yaml')))
    assert s['ended'] == 'stop' and s['closed'] and s['duration_s'] > 5.0
    assert not _nodes_left(run_dir), 'nodes left running after tuna stop'
    # Coils off first: each joint's last commands are 0 V with the coil disabled, and
    # before that it was driven.
    mcap = os.path.join(run_dir, 'live.mcap')
    for i in (1, 2, 3):
        cmds = _decoded(mcap, f'/tuna/joint{i}/coil_command', CoilCommand)
        assert cmds[-1].voltage == 0.0 and not cmds[-1].enable
        first_off = next(k for k, c in enumerate(cmds) if not c.enable)
        assert all(not c.enable and c.voltage == 0.0 for c in cmds[first_off:])
        assert first_off > 100 and all(c.enable for c in cmds[:first_off])


def test_the_live_change_shows_in_the_recording_and_the_summary(live_run):
    _, _, run_dir = live_run
    mcap = os.path.join(run_dir, 'live.mcap')
    active = _decoded(mcap, '/tuna/active_gait', ActiveGait)
    assert [a.source for a in active] == ['parameters', 'set', 'set']
    assert [a.frequency for a in active] == [3.0, 2.0, 2.0]
    assert [a.heading_mode for a in active] == ['off', 'off', 'heading']
    t_change = _stamp(active[1])
    assert t_change > 1.0
    refs = _decoded(mcap, '/tuna/joint1/reference', JointReference)
    assert all(r.frequency == 3.0 for r in refs if _stamp(r) <= t_change)
    after = [r for r in refs if _stamp(r) > t_change + 1.0]
    assert after and all(abs(r.frequency - 2.0) < 1e-3 for r in after)
    # The joint itself swings at the new frequency (from the joint states).
    from tuna_bringup.summary import load_run
    d = load_run(mcap)
    m = (d.joint_t > t_change + 1.5) & (d.joint_t < _stamp(active[2]))
    assert estimate_frequency(d.joint_t[m], d.joint_pos[m, 0], 2.0) == pytest.approx(
        2.0, abs=0.01)
    s = yaml.safe_load(open(os.path.join(run_dir, 'summary.yaml')))
    segs = s['segments']
    assert [g['source'] for g in segs] == ['parameters', 'set', 'set']
    assert [g['frequency_cmd_hz'] for g in segs] == [3.0, 2.0, 2.0]
    assert segs[1]['start_s'] == pytest.approx(t_change)
    assert segs[1]['frequency_hz'] == pytest.approx(2.0, abs=0.01)
    assert segs[2]['heading_cmd_rad'] == 0.2 and segs[1]['heading_cmd_rad'] is None
    for j in segs[1]['joints']:
        assert j['amplitude'] == pytest.approx(j['amplitude_cmd'], rel=0.05)


@pytest.mark.parametrize('command', [('gait', '--frequency', 2), ('heading', '--off'),
                                     ('stop',)])
def test_no_graph_gets_one_line_and_exit_1(command):
    p = tuna(*command, '--domain-id', next_domain(), '--timeout', 1, check=False, timeout=60)
    assert p.returncode == 1
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith('error: no '), p.stderr
    assert 'within 1 s' in lines[0]


SCHEDULE = """
duration: 3.0
schedule:
  - at: 1.0
    gait: {frequency: 2.0, amplitudes: [0.2, 0.2, 0.1]}
  - at: 2.0
    heading: 0.3
"""


def test_a_schedule_runs_deterministically_with_segments(runs_dir, tmp_path):
    cfg = tmp_path / 'experiment.yaml'
    cfg.write_text(SCHEDULE)
    for name in ('sched1', 'sched2'):
        tuna('run', '--config', cfg, '--name', name, '--runs-dir', runs_dir,
             '--domain-id', next_domain(), '--no-status')
    first = _by_topic(os.path.join(runs_dir, 'sched1', 'sched1.mcap'))
    second = _by_topic(os.path.join(runs_dir, 'sched2', 'sched2.mcap'))
    assert set(first) == set(second)
    for topic in set(first) - {'/diagnostics', '/rosout'}:
        assert first[topic] == second[topic], f'{topic} differs between the two runs'
    mcap = os.path.join(runs_dir, 'sched1', 'sched1.mcap')
    active = _decoded(mcap, '/tuna/active_gait', ActiveGait)
    assert [(_stamp(a), a.source, a.schedule_entry) for a in active] == [
        (0.0, 'parameters', 0), (1.0, 'schedule', 1), (2.0, 'schedule', 2)]
    assert list(active[1].amplitude) == [0.2, 0.2, 0.1] and active[1].heading_mode == 'off'
    assert active[2].frequency == 2.0 and active[2].heading_target == 0.3
    # Applied at its simulated time: the references change from the step after 1.0 s on.
    refs = _decoded(mcap, '/tuna/joint1/reference', JointReference)
    assert all(r.frequency == 3.0 for r in refs if _stamp(r) <= 1.0)
    assert next(r for r in refs if _stamp(r) > 1.0).frequency < 3.0
    s = yaml.safe_load(open(os.path.join(runs_dir, 'sched1', 'summary.yaml')))
    segs = s['segments']
    assert [(g['start_s'], g['end_s'], g['schedule_entry']) for g in segs] == [
        (0.0, 1.0, 0), (1.0, 2.0, 1), (2.0, 3.0, 2)]
    assert [g['frequency_cmd_hz'] for g in segs] == [3.0, 2.0, 2.0]
    assert [g['joints'][0]['amplitude_cmd'] for g in segs] == [0.26, 0.2, 0.2]
    assert segs[2]['heading_cmd_rad'] == 0.3
    assert all(np.isfinite(g['mean_speed_mps']) for g in segs)
    text = open(os.path.join(runs_dir, 'sched1', 'summary.txt')).read()
    assert '(schedule entry 2)' in text and 'heading' in text


def test_an_invalid_schedule_is_refused_before_anything_starts(runs_dir, tmp_path):
    cfg = tmp_path / 'bad.yaml'
    cfg.write_text('schedule:\n  - {at: 4.0, gait: {frequency: 2.0}}\n'
                   '  - {at: 3.0, gait: {offsets: [0.4, 0.0, 0.0]}}\n')
    p = tuna('run', '--config', cfg, '--name', 'badsched', '--runs-dir', runs_dir,
             check=False, timeout=60)
    assert p.returncode == 2
    assert 'schedule entry 2 (at 3 s): times must increase' in p.stderr
    assert 'schedule entry 2 (at 3 s): the cpg would refuse the gait: joint 1' in p.stderr
    assert not os.path.exists(os.path.join(runs_dir, 'badsched'))


class Pane:
    """A real terminal: tmux on a server of its own, keys sent, the screen read back."""

    def __init__(self, command, name):
        self.server = f'tuna-test-{os.getpid()}-{name}'
        subprocess.run(['tmux', '-L', self.server, 'new-session', '-d', '-s', name,
                        '-x', '200', '-y', '30', command], check=True)
        self.name = name

    def keys(self, *keys):
        subprocess.run(['tmux', '-L', self.server, 'send-keys', '-t', self.name, *keys],
                       check=True)

    def text(self):
        return subprocess.run(['tmux', '-L', self.server, 'capture-pane', '-p', '-t',
                               self.name], capture_output=True, text=True).stdout

    def wait_for(self, needle, timeout=60):
        end = time.time() + timeout
        while time.time() < end:
            screen = self.text()
            if needle in screen:
                return screen
            time.sleep(0.2)
        raise AssertionError(f'{needle!r} not on the screen:\n{self.text()}')

    def close(self):
        subprocess.run(['tmux', '-L', self.server, 'kill-server'], capture_output=True)


def test_teleop_in_a_real_terminal(runs_dir):
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    run_dir = os.path.join(runs_dir, 'teleop')
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '0', '--name', 'teleop',
         '--runs-dir', str(runs_dir), '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    pane = Pane(f'{os.path.join(ROOT, "tuna")} teleop --domain-id {domain} --timeout 60; '
                'echo TELEOP-EXIT=$?; sleep 600', 'teleop')
    try:
        screen = pane.wait_for('commanded  3.00 Hz', timeout=120)
        assert 'up/down frequency' in screen
        pane.wait_for('achieved   swing 0.2')   # the joints' swing, live
        pane.keys('Up')
        screen = pane.wait_for('frequency 3.25 Hz: accepted')
        pane.wait_for('commanded  3.25 Hz')
        pane.keys('Left')
        pane.wait_for('rad held')
        # Amplitudes x 1.1 per key: the ninth would pass the 0.6 rad joint stop.
        pane.keys(*['+'] * 9)
        screen = pane.wait_for('refused by the cpg')
        assert 'amplitudes 0.613 0.613 0.283: refused by the cpg' in screen, screen
        pane.wait_for('amplitudes 0.557 0.557 0.257 rad')
        assert 'speed +0.' in pane.text()
        pane.keys('S')
        screen = pane.wait_for('TELEOP-EXIT=0', timeout=180)
        assert 'the run has stopped' in screen
        out, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
    finally:
        pane.close()
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    active = _decoded(os.path.join(run_dir, 'teleop.mcap'), '/tuna/active_gait', ActiveGait)
    assert [a.source for a in active][:2] == ['parameters', 'set']
    assert active[1].frequency == 3.25
    assert any(a.heading_mode == 'heading' for a in active)
    assert list(active[-1].amplitude) == pytest.approx([0.26 * 1.1 ** 8, 0.26 * 1.1 ** 8,
                                                        0.12 * 1.1 ** 8], abs=1e-5)
    assert 'Closed:           yes' in tuna('info', run_dir).stdout
    assert not _nodes_left(run_dir)
