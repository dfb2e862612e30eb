"""`tuna gait | heading | stop`: what is asked of the graph, from the arguments (ROS-free)."""

import math

import pytest
from tuna_bringup import cli, live


def _args(*argv):
    return cli.build_parser().parse_args(list(argv))


def test_only_the_keys_given_are_asked_for():
    a = _args('gait', '--frequency', '2')
    assert live._prepare(a) is None and a.changes == {'frequency': 2.0}
    a = _args('gait', '--phase-lag-pi', '0.25', '--amplitudes', '0.2,0.2,0.1',
              '--offsets', '0.1,0,0', '--drive-mode', 'burst', '--domain-id', '7')
    assert live._prepare(a) is None
    assert a.changes == {'phase_lag': pytest.approx(0.25 * math.pi),
                         'amplitudes': [0.2, 0.2, 0.1], 'offsets': [0.1, 0.0, 0.0],
                         'drive_mode': 'burst'}
    assert a.domain_id == 7 and a.namespace == '/tuna' and a.timeout == live.DEFAULT_TIMEOUT_S


@pytest.mark.parametrize('argv,needle', [
    (('gait',), 'nothing to change'),
    (('gait', '--amplitudes', '0.2,x'), '--amplitudes must be comma-separated numbers'),
    (('heading',), 'give a heading in rad, or --off'),
    (('heading', '0.3', '--off'), 'give a heading in rad, or --off'),
])
def test_arguments_refused_before_anything_is_asked(argv, needle, capsys):
    assert cli.main(list(argv)) == 2
    assert needle in capsys.readouterr().err


def test_heading_changes():
    a = _args('heading', '-0.5')
    assert live._prepare(a) is None
    assert a.changes == {'heading_mode': 'heading', 'heading_target': -0.5}
    a = _args('heading', '--off', '--namespace', '/fish2')
    assert live._prepare(a) is None and a.changes == {'heading_mode': 'off'}


def test_describe_gait():
    v = {'frequency': 2.0, 'phase_lag': 0.3 * math.pi, 'amplitudes': [0.26, 0.26, 0.12],
         'offsets': [0.0, 0.0, 0.0], 'drive_mode': 'cruise', 'heading_mode': 'heading',
         'heading_target': 0.5, 'yaw_rate_target': 0.0}
    assert live.describe_gait(v) == ('2 Hz, phase lag 0.3 pi, amplitudes 0.26,0.26,0.12 rad, '
                                     'offsets 0,0,0 rad, cruise; heading +0.500 rad held')
    assert live.describe_gait(dict(v, heading_mode='off')).endswith('no heading control')
