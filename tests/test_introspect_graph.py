"""`tuna topic | node | param` against a running graph (real processes, Fast DDS)."""

import os
import signal
import subprocess
import time

from conftest import next_domain, ROOT, tuna
import pytest
import yaml

NODES = ['/tuna/cpg', '/tuna/joint1_controller', '/tuna/joint2_controller',
         '/tuna/joint3_controller', '/tuna/launcher', '/tuna/recorder', '/tuna/sim',
         '/tuna/state_publisher']


@pytest.fixture(scope='module')
def live_graph(tmp_path_factory):
    """A realtime run that goes on while the tests look into it; its domain id."""
    runs = tmp_path_factory.mktemp('live')
    domain = next_domain()
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    proc = subprocess.Popen(
        [os.path.join(ROOT, 'tuna'), 'run', '--duration', '600', '--timing', 'realtime',
         '--name', 'live', '--runs-dir', str(runs), '--no-status'],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    # Started once a joint state comes through the CLI itself.
    deadline = time.time() + 90
    while time.time() < deadline:
        p = tuna('topic', 'echo', 'joint_states', '--once', '--domain-id', domain,
                 '--timeout', 5, check=False)
        if p.returncode == 0:
            break
        assert proc.poll() is None, proc.communicate()[1][-3000:]
    yield domain
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=60)


def cli(domain, *args, check=True):
    # A loaded machine (CI) took over 2 s to discover a node's parameter services.
    return tuna(*args, '--domain-id', domain, '--timeout', 20, check=check, timeout=90)


def test_node_and_topic_lists_show_the_graph(live_graph):
    nodes = cli(live_graph, 'node', 'list').stdout.split()
    assert nodes == sorted(nodes) and set(NODES) <= set(nodes), nodes
    assert not any(n.rsplit('/', 1)[-1].startswith('_') for n in nodes)   # hidden ones
    lines = cli(live_graph, 'topic', 'list', '-t').stdout.splitlines()
    assert '/tuna/joint_states [sensor_msgs/msg/JointState]' in lines
    assert '/tuna/joint2/coil_command [tuna_msgs/msg/CoilCommand]' in lines
    assert '/clock [rosgraph_msgs/msg/Clock]' in lines
    plain = cli(live_graph, 'topic', 'list').stdout.splitlines()
    assert '/tuna/joint_states' in plain and plain == sorted(plain)


def test_echo_decodes_standard_and_tuna_messages(live_graph):
    out = cli(live_graph, 'topic', 'echo', 'joint_states', '--once').stdout
    assert out.count('---') == 1
    msg = yaml.safe_load(out.split('---')[0])
    assert msg['name'] == ['joint1', 'joint2', 'joint3'] and len(msg['position']) == 3
    assert set(msg['header']['stamp']) == {'sec', 'nanosec'}
    out = cli(live_graph, 'topic', 'echo', '/tuna/joint2/coil_command', '--once').stdout
    cmd = yaml.safe_load(out.split('---')[0])
    assert cmd['joint_index'] == 2 and isinstance(cmd['voltage'], float)
    # --duration: streams for that long, then stops by itself.
    t0 = time.monotonic()
    out = cli(live_graph, 'topic', 'echo', 'odom', '--duration', 1.5).stdout
    assert out.count('---') > 20 and time.monotonic() - t0 < 30


def test_hz_reports_the_control_rate(live_graph):
    out = cli(live_graph, 'topic', 'hz', 'joint_states', '--duration', 3.5).stdout
    rates = [float(line.split(':')[1]) for line in out.splitlines()
             if line.startswith('average rate:')]
    assert rates, out
    # Wall-time receipt of a 100 Hz realtime stream on a shared machine.
    assert 80.0 < rates[-1] < 120.0, out
    assert '\tmin: ' in out and 'window: ' in out


def test_params_are_listed_read_and_set_through_the_nodes_checks(live_graph):
    names = cli(live_graph, 'param', 'list', 'sim').stdout.split()
    assert 'bus_voltage' in names and names == sorted(names)
    assert cli(live_graph, 'param', 'get', 'sim', 'bus_voltage').stdout.strip() == \
        'Double value is: 13.5'
    assert cli(live_graph, 'param', 'get', 'cpg', 'amplitudes').stdout.strip() == \
        "Double values are: array('d', [0.26, 0.26, 0.12])"
    p = cli(live_graph, 'param', 'set', 'cpg', 'frequency', '2.5')
    assert p.stdout.strip() == 'Set parameter successful'
    assert cli(live_graph, 'param', 'get', 'cpg', 'frequency').stdout.strip() == \
        'Double value is: 2.5'
    p = cli(live_graph, 'param', 'set', 'cpg', 'frequency', '99', check=False)
    assert p.returncode == 1 and p.stdout.startswith('Setting parameter failed:'), p.stdout
    p = cli(live_graph, 'param', 'get', 'sim', 'no_such_parameter', check=False)
    assert p.returncode == 1 and p.stdout.strip() == 'Parameter not set.'


def test_what_is_not_there_gets_one_line_and_exit_1(live_graph):
    empty = next_domain()
    for args in (('node', 'list'), ('topic', 'list'), ('topic', 'echo', 'joint_states'),
                 ('topic', 'hz', 'joint_states'), ('param', 'get', 'sim', 'seed')):
        t0 = time.monotonic()
        p = tuna(*args, '--domain-id', empty, '--timeout', 1, check=False, timeout=60)
        assert p.returncode == 1, (args, p.stdout, p.stderr)
        assert p.stderr.startswith('error: ') and len(p.stderr.strip().splitlines()) == 1, \
            p.stderr
        assert time.monotonic() - t0 < 30
    p = cli(live_graph, 'topic', 'echo', 'no_such_topic', check=False)
    assert p.returncode == 1 and 'no_such_topic is not published' in p.stderr
    p = cli(live_graph, 'param', 'get', 'no_such_node', 'x', check=False)
    assert p.returncode == 1 and '/tuna/no_such_node does not answer' in p.stderr
