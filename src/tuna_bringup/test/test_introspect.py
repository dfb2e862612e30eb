"""The introspection commands' formatting, in the ros2 CLI's shapes (ROS-free parts)."""

import array

import numpy as np
import yaml

from tuna_bringup.introspect import (hz_report, message_yaml, param_value_line, parse_value,
                                     resolve, to_plain)


class _Msg:
    """A stand-in with the generated classes' field listing (to_plain reads only that)."""

    def __init__(self, **fields):
        self._fields = fields
        for k, v in fields.items():
            setattr(self, k, v)

    def get_fields_and_field_types(self):
        return {k: '' for k in self._fields}


def test_a_message_prints_as_block_yaml_in_field_order_then_a_separator() -> None:
    msg = _Msg(header=_Msg(stamp=_Msg(sec=1, nanosec=5), frame_id=''),
               name=['joint1', 'joint2'], position=array.array('d', [0.25, -0.5]),
               velocity=np.array([], dtype=float), data=b'\x01\x02', gain=np.float64(2.0))
    text = message_yaml(msg)
    assert text.endswith('\n---')
    assert text.splitlines()[:4] == ['header:', '  stamp:', '    sec: 1', '    nanosec: 5']
    assert "  frame_id: ''" in text and 'name:\n- joint1\n- joint2\n' in text
    assert 'velocity: []' in text
    back = yaml.safe_load(text[:-len('---')])
    assert back['position'] == [0.25, -0.5] and back['data'] == [1, 2] and back['gain'] == 2.0
    assert list(back) == ['header', 'name', 'position', 'velocity', 'data', 'gain']
    assert to_plain(np.int32(3)) == 3


def test_hz_report_has_ros2s_two_lines() -> None:
    assert hz_report([0.0]) is None
    stamps = [0.01 * k for k in range(101)]
    lines = hz_report(stamps).splitlines()
    assert lines[0] == 'average rate: 100.000'
    assert lines[1].startswith('\tmin: 0.010s max: 0.010s std dev: 0.0000')
    assert lines[1].endswith('window: 101')
    # The window keeps the last intervals only: a slow start falls out of it.
    lines = hz_report([0.0, 1.0] + [1.0 + 0.1 * k for k in range(1, 11)], window=10)
    assert lines.splitlines()[0] == 'average rate: 10.000'


def test_parameter_values_print_as_ros2_param_get_does() -> None:
    assert param_value_line(3, 13.5) == 'Double value is: 13.5'
    assert param_value_line(2, 3) == 'Integer value is: 3'
    assert param_value_line(1, True) == 'Boolean value is: True'
    assert param_value_line(4, 'water') == 'String value is: water'
    assert param_value_line(8, [0.26, 0.12]) == "Double values are: array('d', [0.26, 0.12])"
    assert param_value_line(7, [1, 2]) == "Integer values are: array('q', [1, 2])"
    assert param_value_line(9, ['a']) == "String values are: ['a']"
    assert param_value_line(0, None) == 'Parameter not set.'


def test_values_and_names_are_read_as_the_ros2_cli_reads_them() -> None:
    assert parse_value('3') == 3 and parse_value('0.5') == 0.5 and parse_value('true') is True
    assert parse_value('[0.2, 0.1]') == [0.2, 0.1] and parse_value('water') == 'water'
    assert parse_value('a: [') == 'a: ['
    assert resolve('joint_states', '/tuna') == '/tuna/joint_states'
    assert resolve('/clock', '/tuna') == '/clock'
    assert resolve('sim', '/fish2/') == '/fish2/sim'
