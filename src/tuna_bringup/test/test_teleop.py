"""`tuna teleop`'s keys, window and screen, ROS-free."""

import math

import pytest
from tuna_bringup.teleop import parse_keys, SwingWindow, Teleop

GAIT = {'frequency': 3.0, 'phase_lag': 0.3 * math.pi, 'amplitudes': [0.26, 0.26, 0.12],
        'offsets': [0.0, 0.0, 0.0], 'heading_mode': 'off', 'heading_target': 0.0}


def test_keys_from_terminal_input():
    assert parse_keys('\x1b[A\x1b[Bq') == (['up', 'down', 'q'], '')
    assert parse_keys('\x1bOC\x1bOD') == (['right', 'left'], '')
    # A sequence cut between two reads is kept for the next.
    keys, rest = parse_keys('+\x1b[')
    assert keys == ['+'] and rest == '\x1b['
    assert parse_keys(rest + 'A') == (['up'], '')
    assert parse_keys('\x1b[Z ') == ([' '], '')   # an unknown sequence is dropped


def test_each_key_asks_for_only_what_it_changes():
    t = Teleop()
    assert t.on_key('up') is None and 'no gait' in t.last   # nothing known yet
    t.on_active(GAIT)
    assert t.on_key('up') == ('frequency 3.25 Hz', {'frequency': 3.25})
    # Keys faster than the cpg's answers add up.
    assert t.on_key('up') == ('frequency 3.5 Hz', {'frequency': 3.5})
    t.on_active(GAIT)
    assert t.on_key('down') == ('frequency 2.75 Hz', {'frequency': 2.75})
    t.answer('frequency 2.75 Hz', False, 'no')    # refused: back to what the cpg runs
    assert t.gait['frequency'] == 3.0
    t.on_active(GAIT)
    t.gait['frequency'] = 8.0
    assert t.on_key('up')[1] == {'frequency': 8.0}          # the cpg's range
    t.gait['frequency'] = 0.1
    assert t.on_key('down')[1] == {'frequency': 0.0}
    what, changes = t.on_key('+')
    assert changes == {'amplitudes': [pytest.approx(0.286), pytest.approx(0.286),
                                      pytest.approx(0.132)]}
    t.on_active(GAIT)
    assert t.on_key('-')[1]['amplitudes'][2] == pytest.approx(0.12 / 1.1, abs=1e-6)
    assert t.on_key('h') == ('no heading control', {'heading_mode': 'off'})
    assert t.on_key('x') is None and not t.quit


def test_heading_keys_start_from_the_fish_then_from_the_target():
    t = Teleop()
    t.gait = dict(GAIT)
    t.heading = 0.42
    # Not held yet: from where the fish points; left turns left (+).
    assert t.on_key('left') == ('heading +0.52 rad',
                                {'heading_mode': 'heading', 'heading_target': 0.52})
    # The target held (asked for) is the base of the next key.
    assert t.on_key('right')[1] == {'heading_mode': 'heading', 'heading_target': 0.42}
    t.gait['heading_target'] = 3.1
    assert t.on_key('left')[1]['heading_target'] == pytest.approx(math.pi, abs=1e-6)


def test_space_glides_and_swims_on_with_the_amplitudes_before():
    t = Teleop()
    t.gait = dict(GAIT)
    assert t.on_key(' ') == ('glide (amplitudes 0)', {'amplitudes': [0.0, 0.0, 0.0]})
    t.gait['amplitudes'] = [0.0, 0.0, 0.0]
    what, changes = t.on_key(' ')
    assert changes == {'amplitudes': [0.26, 0.26, 0.12]} and what.startswith('swim on')


def test_quit_and_stop():
    t = Teleop()
    assert t.on_key('q') is None and t.quit and not t.stop_run
    t = Teleop()
    assert t.on_key('S') is None and t.quit and t.stop_run


def test_answers_and_the_three_lines():
    t = Teleop()
    t.gait = dict(GAIT, heading_mode='heading', heading_target=0.3)
    t.heading = 0.25
    t.answer('frequency 9 Hz', False, 'Parameter frequency out of range')
    lines = t.lines([0.259, 0.26, 0.12], 0.16)
    assert lines[0] == ('commanded  3.00 Hz  lag 0.30 pi  amplitudes 0.260 0.260 0.120 rad  '
                        'heading +0.30 rad held')
    assert lines[1] == ('achieved   swing 0.259 0.260 0.120 rad  speed +0.160 m/s  '
                        'heading +0.25 rad')
    assert lines[2] == ('last       frequency 9 Hz: refused by the cpg: Parameter frequency '
                        'out of range')
    t.answer('frequency 2 Hz', True)
    assert t.lines(None, None)[2] == 'last       frequency 2 Hz: accepted'
    assert t.lines(None, None)[1] == 'achieved   swing -  speed -  heading +0.25 rad'


def test_the_swing_window():
    w = SwingWindow(window=1.0)
    assert w.swing() is None and w.speed() is None
    for k in range(300):
        t = k * 0.01
        w.add_joints(t, [0.1 + 0.2 * math.sin(2 * math.pi * 3 * t), 0.05])
        w.add_speed(t, 0.1 if t < 1.5 else 0.2)
    swing = w.swing()
    assert swing[0] == pytest.approx(0.2, abs=1e-3) and swing[1] == 0.0
    assert w.speed() == pytest.approx(0.2)   # the last second only
    w.add_joints(0.5, [0.0, 0.0])            # time went back: a new run
    assert w.swing() is None
