"""The shipped Foxglove layout: generated, complete, and every plotted path a real field."""

import importlib
import json
import os

from tuna_bringup import foxglove_layout

LAYOUT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), 'config',
                      'foxglove_layout.json')
TYPES = {'joint_states': 'sensor_msgs/JointState', 'odom': 'nav_msgs/Odometry',
         'reference': 'tuna_msgs/JointReference', 'coil_command': 'tuna_msgs/CoilCommand',
         'swing_estimate': 'tuna_msgs/SwingEstimate'}


def _leaves(node):
    if isinstance(node, str):
        return [node]
    assert set(node) == {'first', 'second', 'direction', 'splitPercentage'}
    assert node['direction'] in ('row', 'column') and 0 < node['splitPercentage'] < 100
    return _leaves(node['first']) + _leaves(node['second'])


def _message_class(type_name):
    pkg, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.msg'), name)


def _field_type(cls, path):
    """The ROS type of ``path`` ('twist.twist.linear.x', 'position[0]') in ``cls``."""
    for part in path.split('.'):
        name, _, index = part.partition('[')
        ftype = cls.get_fields_and_field_types()[name]
        if index:
            assert ftype.startswith('sequence<'), (path, ftype)
            ftype = ftype[len('sequence<'):-1]
        if '/' in ftype:
            cls = _message_class(ftype)
        else:
            cls = ftype
    return cls


def test_the_shipped_layout_is_the_generated_one():
    with open(LAYOUT, encoding='utf-8') as f:
        text = f.read()
    assert text == foxglove_layout.to_json(foxglove_layout.layout()), (
        'regenerate config/foxglove_layout.json (python -m tuna_bringup.foxglove_layout)')
    data = json.loads(text)
    assert set(data) == {'configById', 'globalVariables', 'userNodes', 'playbackConfig',
                         'layout'}
    leaves = _leaves(data['layout'])
    assert sorted(leaves) == sorted(data['configById'])
    assert {p.split('!')[0] for p in leaves} == {'3D', 'Plot', 'DiagnosticSummary'}


def test_the_scene_shows_the_fish_in_odom():
    cfg = foxglove_layout.panels()['3D!tuna']
    assert cfg['followTf'] == 'odom'
    assert cfg['topics']['/tuna/robot_description']['visible']
    assert cfg['topics']['/tuna/markers']['visible']
    assert cfg['layers']['grid']['layerId'] == 'foxglove.Grid'


def test_every_plot_path_is_a_numeric_field_of_its_topic():
    plotted = []
    for pid, cfg in foxglove_layout.panels().items():
        if not pid.startswith('Plot!'):
            continue
        for series in cfg['paths']:
            topic, _, path = series['value'].partition('.')
            assert topic.startswith('/tuna/')
            kind = topic.rsplit('/', 1)[1]
            assert _field_type(_message_class(TYPES[kind]), path) in ('double', 'float')
            plotted.append(series['value'])
    for i in (1, 2, 3):
        assert f'/tuna/joint_states.position[{i - 1}]' in plotted
        for field in ('reference.angle', 'coil_command.voltage', 'swing_estimate.amplitude'):
            assert f'/tuna/joint{i}/{field}' in plotted
    assert '/tuna/odom.twist.twist.linear.x' in plotted
    assert foxglove_layout.panels()['DiagnosticSummary!graph']['topicToRender'] == \
        '/diagnostics'
