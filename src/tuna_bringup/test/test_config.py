"""Run configuration: defaults, overrides and refusals with reasons."""

import pytest
from tuna_bringup import config


def test_defaults_are_valid_and_the_papers_gait():
    cfg = config.load_config()
    assert cfg['gait']['frequency'] == 3.0
    assert cfg['gait']['amplitudes'] == [0.26, 0.26, 0.12]
    assert config.validate(cfg) == []


def test_file_then_flags(tmp_path):
    f = tmp_path / 'c.yaml'
    f.write_text('duration: 2.5\ngait:\n  frequency: 2.0\n')
    cfg = config.load_config(str(f), {'gait': {'frequency': 4.0}})
    assert cfg['duration'] == 2.5 and cfg['gait']['frequency'] == 4.0
    assert cfg['gait']['phase_lag_pi'] == 0.3


@pytest.mark.parametrize('over,needle', [
    ({'duration': -1.0}, 'duration'),
    ({'gait': {'frequency': float('nan')}}, 'finite'),
    ({'gait': {'frequency': 9.0}}, 'gait.frequency'),
    ({'gait': {'amplitudes': [0.5, 0.2, 0.1], 'offsets': [0.2, 0, 0]}}, 'joint limit'),
    ({'gait': {'drive_mode': 'turbo'}}, 'drive_mode'),
    ({'sim': {'dt': 0.003}}, 'divide'),
    ({'bogus': 1}, 'unknown key'),
])
def test_refusals(over, needle):
    with pytest.raises(ValueError) as err:
        config.load_config(None, over)
    assert needle in str(err.value)


def test_parse_list():
    assert config.parse_list('0.1, 0.2,0.3', 'x') == [0.1, 0.2, 0.3]
    with pytest.raises(ValueError):
        config.parse_list('a,b', '--amplitudes')


def test_the_simulator_waits_for_the_subscribers_of_the_graph_it_is_started_in():
    # The start check counts matched readers against these, not only against the
    # simulator's own graph view, which can lag a peer's (a sample lost to the recorder).
    from tuna_bringup import launcher
    cfg = config.load_config()
    sim = next(n for n in launcher.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'sim')
    got = {k: v for k, v in sim.params.items() if k.startswith('start_subscribers_')}
    # /clock: cpg, three controllers, recorder, launcher; joint states: controllers, recorder,
    # state publisher; odom: recorder, launcher, state publisher.
    assert got == {'start_subscribers_clock': 6, 'start_subscribers_joint_states': 5,
                   'start_subscribers_imu': 1, 'start_subscribers_odom': 3}
    # Each coil-command reader must have matched its controller too.
    assert sim.params['start_publishers_inputs'] == 1
    cfg['cpg']['heading_mode'] = 'heading'
    sim = next(n for n in launcher.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'sim')
    assert sim.params['start_subscribers_imu'] == 2
