"""Run configuration: defaults, overrides and refusals with reasons."""

import pytest
from tuna_bringup import config
from tuna_joint_control import node_params as controller_params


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
    ({'duration': 3601.0}, 'duration'),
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


def test_timing_flag_sets_the_timing_of_either_backend():
    from tuna_bringup import cli, graph
    a = cli.build_parser().parse_args(['run', '--backend', 'hbridge', '--timing', 'lockstep'])
    cfg = config.load_config(None, cli._run_overrides(a))
    assert cfg['board_timing'] == cfg['sim']['timing'] == 'lockstep'
    nodes = {n.name: n.params for n in graph.graph_nodes(cfg, '/tmp/x.mcap')}
    # A lockstep board: the graph on its /clock, the controllers pair exact, the bridge
    # starts on hbridge/start once matched and stops answering at the run's end.
    assert nodes['hbridge']['timing'] == 'lockstep' and nodes['cpg']['use_sim_time']
    assert nodes['joint1_controller']['pairing'] == 'exact' and nodes['state_publisher'][
        'odometry']
    assert nodes['hbridge']['autostart'] is False and nodes['hbridge']['duration'] == 10.0
    assert nodes['hbridge']['start_subscribers_clock'] == 6
    assert graph.expected_graph(cfg)['/clock'][0] == {'hbridge'}
    # The board's default is real time, whatever the simulator's.
    cfg = config.load_config(None, {'backend': 'hbridge'})
    nodes = {n.name: n.params for n in graph.graph_nodes(cfg, '/tmp/x.mcap')}
    assert nodes['hbridge']['timing'] == 'realtime' and not nodes['cpg']['use_sim_time']
    assert 'autostart' not in nodes['hbridge'] and '/clock' not in graph.expected_graph(cfg)
    assert nodes['joint1_controller']['pairing'] == 'latest'
    with pytest.raises(ValueError, match='board_timing must be one of'):
        config.load_config(None, {'board_timing': 'fast'})


def test_duration_zero_runs_until_stopped():
    from tuna_bringup import graph
    cfg = config.load_config(None, {'duration': 0.0})
    sim = next(n for n in graph.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'sim')
    assert sim.params['duration'] == 0.0   # the simulator's "no end"


SCHEDULE = [{'at': 1.0, 'gait': {'frequency': 2.0, 'phase_lag_pi': 0.25}},
            {'at': 2.0, 'heading': 0.5}, {'at': 2.5, 'heading': 'off'},
            {'at': 3.0, 'gait': {'amplitudes': [0.2, 0.2, 0.1]}}]


def test_a_schedule_reaches_the_cpg_in_its_units():
    import json
    import math
    from tuna_bringup import graph
    cfg = config.load_config(None, {'schedule': SCHEDULE})
    cpg = next(n for n in graph.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'cpg')
    got = json.loads(cpg.params['schedule'])
    assert got[0] == {'at': 1.0, 'gait': {'frequency': 2.0, 'phase_lag': 0.25 * math.pi}}
    assert got[1] == {'at': 2.0, 'heading': 0.5} and got[2] == {'at': 2.5, 'heading': 'off'}
    assert got[3]['gait'] == {'amplitudes': [0.2, 0.2, 0.1]}
    # No schedule: the parameter is empty.
    cpg = next(n for n in graph.graph_nodes(config.load_config(), '/tmp/x.mcap')
               if n.name == 'cpg')
    assert cpg.params['schedule'] == ''


@pytest.mark.parametrize('schedule,needle', [
    ([{'at': 2.0, 'gait': {'frequency': 2.0}}, {'at': 2.0, 'gait': {'frequency': 1.0}}],
     'schedule entry 2 (at 2 s): times must increase'),
    ([{'at': 3.0, 'heading': 0.1}, {'at': 1.0, 'heading': 0.2}], 'times must increase'),
    # A gait the cpg would refuse: the merged gait, checked with the cpg's own checks.
    ([{'at': 1.0, 'gait': {'offsets': [0.4, 0.0, 0.0]}}],
     'schedule entry 1 (at 1 s): the cpg would refuse the gait: joint 1'),
    ([{'at': 1.0, 'gait': {'frequency': 9.0}}], 'frequency'),
    ([{'at': 1.0, 'gait': {'amplitudes': [0.1, 0.1]}}], 'amplitude'),
    ([{'at': 1.0, 'gait': {'speed': 2.0}}], "unknown gait key 'speed'"),
    ([{'at': 1.0, 'gait': {'frequency': 'fast'}}], 'finite number'),
    ([{'at': 1.0, 'heading': 4.0}], 'heading must be'),
    ([{'at': -1.0, 'heading': 0.1}], 'at must be'),
    ([{'at': 1.0}], 'changes nothing'),
    ([{'at': 1.0, 'gait': {'frequency': 2.0}, 'speed': 1}], "unknown key(s) 'speed'"),
    ([{'at': 12.0, 'gait': {'frequency': 2.0}}], 'not before the end of the run'),
    ({'at': 1.0}, 'schedule must be a list'),
])
def test_a_schedule_is_refused_with_the_reason(schedule, needle):
    with pytest.raises(ValueError) as err:
        config.load_config(None, {'schedule': schedule})
    assert needle in str(err.value)


def test_an_open_ended_run_takes_a_schedule_at_any_time():
    config.load_config(None, {'duration': 0.0, 'schedule': [{'at': 100.0, 'heading': 0.1}]})


def test_parse_list():
    assert config.parse_list('0.1, 0.2,0.3', 'x') == [0.1, 0.2, 0.3]
    with pytest.raises(ValueError):
        config.parse_list('a,b', '--amplitudes')


def test_the_simulator_waits_for_the_subscribers_of_the_graph_it_is_started_in():
    # The start check counts matched readers against these, not only against the
    # simulator's own graph view, which can lag a peer's (a sample lost to the recorder).
    from tuna_bringup import graph
    cfg = config.load_config()
    sim = next(n for n in graph.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'sim')
    got = {k: v for k, v in sim.params.items() if k.startswith('start_subscribers_')}
    # /clock: cpg, three controllers, recorder, launcher; joint states: controllers, recorder,
    # state publisher; imu: recorder, cpg (its gyro heading counts from the start, whatever
    # its heading mode); odom: recorder, launcher, state publisher.
    assert got == {'start_subscribers_clock': 6, 'start_subscribers_joint_states': 5,
                   'start_subscribers_imu': 2, 'start_subscribers_odom': 3}
    # Each coil-command reader must have matched its controller too.
    assert sim.params['start_publishers_inputs'] == 1


# ---------------------------------------------------------------- what the nodes would refuse
# Every parameter the launcher hands a node with a parameter table, and how to make the
# configuration produce a given value of it (None: set by the launcher, not by the user).
def _tables():
    """The nodes' own tables, taken from their packages (not from the configuration module)."""
    from tuna_cpg.node_params import CPG
    from tuna_description.node_params import STATE_PUBLISHER
    from tuna_joint_control.node_params import CONTROLLER
    from tuna_sim.node_params import SIM
    from tuna_bringup.node_params import RECORDER
    return {'sim': SIM, 'cpg': CPG, 'joint_controller': CONTROLLER,
            'state_publisher': STATE_PUBLISHER, 'recorder': RECORDER}


def _param_setters():
    from tuna_bringup import graph
    cfg = config.load_config()
    pi = 3.141592653589793
    return graph, cfg, {
        'n_joints': lambda v: {'gait': {'amplitudes': [0.1] * v, 'offsets': [0.0] * v}},
        'joint_index': lambda v: {'gait': {'amplitudes': [0.1] * v, 'offsets': [0.0] * v}},
        'bus_voltage': lambda v: {'sim': {'bus_voltage': v}},
        'control_rate': lambda v: {'sim': {'control_rate': v}},
        'rate': lambda v: {'sim': {'control_rate': v}},
        'dt': lambda v: {'sim': {'dt': v}},
        'command_delay': lambda v: {'sim': {'command_delay': v}},
        'duration': lambda v: {'duration': v},
        'seed': lambda v: {'seed': v},
        'convergence_time': lambda v: {'cpg': {'convergence_time': v}},
        'heading_target': lambda v: {'cpg': {'heading_target': v}},
        'frequency': lambda v: {'gait': {'frequency': v}},
        'phase_lag': lambda v: {'gait': {'phase_lag_pi': v / pi}},
        'max_bag_size': lambda v: {'recording': {'max_bag_size': v}},
        'max_bag_duration': lambda v: {'recording': {'max_bag_duration': v}},
    }


# Set by the launcher from choices the configuration checks itself, or derived: nothing a user
# can push outside the node's range (each is listed so a new parameter cannot go unnoticed).
DERIVED = {'use_sim_time', 'autostart', 'frame_prefix', 'start_publishers_inputs',
           'joints', 'env', 'fin_joint', 'timing', 'correction_prior_env', 'heading_mode',
           'swing_correction', 'amplitudes', 'offsets', 'drive_mode', 'mode', 'estimator',
           'pairing', 'odometry', 'schedule', 'output'}


def _outside(spec):
    """Values just outside the spec's range (none that the config's own duration bound, or
    the integer type, makes impossible to reach)."""
    span = spec.hi - spec.lo
    step = 1 if isinstance(spec.default, int) else max(1e-3 * span, 1e-9)
    return [spec.lo - step, spec.hi + step]


def test_every_parameter_the_launcher_sets_is_in_the_nodes_table_or_derived():
    graph, cfg, setters = _param_setters()
    tables = _tables()
    for node in graph.graph_nodes(cfg, '/tmp/x.mcap'):
        specs = tables.get(node.executable)
        if specs is None:
            assert node.executable in ('recorder', 'view', 'hbridge_bridge'), node.executable
            continue
        for key in node.params:
            if key.startswith('start_subscribers_') or key in DERIVED or key == 'use_sim_time':
                continue
            assert key in specs, f'{node.name} gets {key}, which its table does not hold'
            assert key in setters, f'no test pushes {node.name}.{key} out of its range'


def test_a_value_outside_any_nodes_range_is_refused_by_the_configuration():
    graph, cfg, setters = _param_setters()
    tables = _tables()
    tried = {}
    for node in graph.graph_nodes(cfg, '/tmp/x.mcap'):
        specs = tables.get(node.executable, {})
        for key in node.params:
            spec = specs.get(key)
            if spec is None or key not in setters or spec.lo is None:
                continue
            for value in _outside(spec):
                if key in ('n_joints', 'joint_index') and value < 1:
                    continue  # no amplitudes: refused as an empty list
                bad = config.merge(cfg, setters[key](value))
                reasons = config.validate(bad)
                if key == 'duration':
                    # The run's own range is narrower: [0, 3600] s against [0, 1e6].
                    assert any(r.startswith('duration') for r in reasons), reasons
                    continue
                # The setter reaches the parameter, and the node's range refuses it.
                got = [n.params[key] for n in graph.graph_nodes(bad, '/tmp/x.mcap')
                       if n.executable == node.executable]
                assert pytest.approx(value, rel=1e-12) in got, (node.name, key, got, value)
                assert any(f"the {node.executable} node's {key} " in r for r in reasons), (
                    node.name, key, value, reasons)
                tried[node.executable] = tried.get(node.executable, 0) + 1
    assert set(tried) == set(tables) and sum(tried.values()) >= 20, tried


def test_bus_voltage_and_joint_count_refused_with_all_reasons():
    # tuna run --bus-voltage 0.5 --amplitudes 0.1,0.1,0.1,0.1: both reasons, before a start.
    with pytest.raises(ValueError) as err:
        config.load_config(None, {'sim': {'bus_voltage': 0.5},
                                  'gait': {'amplitudes': [0.1] * 4, 'offsets': [0.0] * 4}})
    text = str(err.value)
    assert "sim.bus_voltage: the sim node's bus_voltage = 0.5 is outside [1, 48] V" in text
    assert "the joint_controller node's bus_voltage = 0.5" in text
    assert "gait.amplitudes (one per joint): the sim node's n_joints = 4" in text
    # With the board: its three bridges.
    with pytest.raises(ValueError) as err:
        config.load_config(None, {'backend': 'hbridge',
                                  'gait': {'amplitudes': [0.1] * 4, 'offsets': [0.0] * 4}})
    assert 'the board has 3 joints' in str(err.value)


def test_what_the_bridge_would_refuse_is_refused_before_a_start():
    # The bridge's own parameter table: a telemetry rate the board cannot give.
    with pytest.raises(ValueError) as err:
        config.load_config(None, {'backend': 'hbridge', 'sim': {'control_rate': 2000.0}})
    assert ("sim.control_rate: the hbridge_bridge node's telemetry_rate = 2000 is outside "
            "[10, 1000] Hz") in str(err.value)
    assert controller_params.hbridge_problems({'reconnect_min': 2.0, 'reconnect_max': 1.0}) \
        == ['reconnect_max = 1.0 must not be below reconnect_min = 2.0']
    assert controller_params.hbridge_problems({'joint_direction': [1.0, 0.5, 1.0]})[0] \
        .startswith('calibration refused: ')
    assert controller_params.hbridge_problems({}) == []


def test_a_badly_typed_value_does_not_hide_the_other_reasons():
    reasons = config.validate(config.merge(config.load_config(), {
        'gait': {'frequency': float('nan'), 'amplitudes': [0.5, 0.5, 0.1],
                 'offsets': [0.2, 0.0, 0.0]},
        'sim': {'joints': 'magic', 'bus_voltage': 60.0}, 'seed': -1}))
    assert len(reasons) == 6, reasons
    text = '\n'.join(reasons)
    for needle in ('gait.frequency must be a finite number', 'sim.joints must be one of',
                   'joint 1: |offset| + amplitude = 0.7', "sim node's bus_voltage = 60.0",
                   "joint_controller node's bus_voltage = 60.0", "sim node's seed = -1"):
        assert needle in text


def test_the_nodes_cross_checks_are_asked():
    reasons = config.validate(config.merge(config.load_config(), {
        'sim': {'command_delay': 0.0015}, 'namespace': '/fish 2'}))
    assert any('command_delay must be a multiple of dt' in r for r in reasons), reasons
    assert any(r.startswith('namespace must be absolute') for r in reasons), reasons


# ---------------------------------------------------------------- default.yaml, the user's view
def _owners():
    """Each key of config/default.yaml -> the defaults of what owns it (a core's dataclass or
    constant, a node's declared default), in the YAML's units."""
    import math
    from tuna_common import constants, names
    from tuna_cpg.cpg import CpgConfig
    from tuna_joint_control.controller import JointControllerConfig
    from tuna_joint_control.hbridge import DEFAULT_TIMING, REARM_AFTER_FAULT
    from tuna_sim.params import BodyParams, COMMAND_DELAY_S, EMJointParams
    from tuna_sim.sweep import SweepConfig
    t = _tables()
    sim, cpg, ctl = t['sim'], t['cpg'], t['joint_controller']
    return {
        'seed': [sim['seed'].default],
        'board_timing': [DEFAULT_TIMING],   # the bridge's timing parameter
        'rearm_after_fault': [REARM_AFTER_FAULT],
        'namespace': [names.DEFAULT_NAMESPACE],
        'gait.frequency': [constants.FIG17_FREQUENCY_HZ, cpg['frequency'].default],
        'gait.phase_lag_pi': [constants.FIG17_PHASE_LAG_PI,
                              cpg['phase_lag'].default / math.pi],
        'gait.amplitudes': [list(constants.FIG17_AMPLITUDES_RAD), cpg['amplitudes'].default,
                            list(SweepConfig.amplitudes)],
        'gait.offsets': [cpg['offsets'].default],
        'gait.drive_mode': [cpg['drive_mode'].default, SweepConfig.drive_mode],
        'sim.joints': [sim['joints'].default],
        'sim.env': [sim['env'].default, SweepConfig.env],
        'sim.fin_joint': [sim['fin_joint'].default, BodyParams().fin_joint],
        'sim.bus_voltage': [constants.BUS_VOLTAGE_V, sim['bus_voltage'].default,
                            ctl['bus_voltage'].default, EMJointParams().v_bus,
                            JointControllerConfig().bus_voltage, SweepConfig.bus_voltage],
        'sim.timing': [sim['timing'].default],
        'sim.control_rate': [constants.CONTROL_RATE_HZ, sim['control_rate'].default,
                             cpg['rate'].default, JointControllerConfig().sample_rate_hz,
                             SweepConfig.control_rate],
        'sim.dt': [sim['dt'].default],
        'sim.command_delay': [COMMAND_DELAY_S, sim['command_delay'].default],
        'controller.mode': [ctl['mode'].default],
        'controller.estimator': [ctl['estimator'].default, JointControllerConfig().estimator,
                                 SweepConfig.estimator],
        'cpg.convergence_time': [cpg['convergence_time'].default,
                                 CpgConfig().convergence_time_s],
        'cpg.heading_mode': [cpg['heading_mode'].default],
        'cpg.heading_target': [cpg['heading_target'].default],
        'recording.max_bag_size': [t['recorder']['max_bag_size'].default],
        'recording.max_bag_duration': [t['recorder']['max_bag_duration'].default],
    }


# What only the run has (no core or node default to agree with), and where the run's default
# differs on purpose from a node's own.
RUN_ONLY = {'name', 'runs_dir', 'duration', 'domain_id', 'backend', 'port', 'view.enabled',
            'view.host', 'view.port', 'view.allow', 'schedule', 'realtime.priority',
            'realtime.cpus', 'compose'}
DIFFERENT = {
    # The run closes the loop over the whole graph (the cpg's gait corrector, set by the
    # launcher with swing_correction); a joint controller started alone stays in open loop.
    'controller.mode': ('closed_loop', 'open_loop'),
    # A run arms its bridge again after a fault; a bridge started alone stays disarmed.
    'rearm_after_fault': (True, False),
}


def _flat(d, prefix=''):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _flat(v, f'{prefix}{k}.')
        else:
            yield f'{prefix}{k}', v


def test_default_yaml_is_the_cores_defaults():
    yaml_defaults = dict(_flat(config.load_yaml(config.default_config_path())))
    owners = _owners()
    assert set(yaml_defaults) == set(owners) | RUN_ONLY, 'a key without an owner (or gone)'
    for key, owned in owners.items():
        value = yaml_defaults[key]
        if key in DIFFERENT:
            assert (value, owned[0]) == DIFFERENT[key], key
            continue
        for d in owned:
            same = d == value if isinstance(value, str) else d == pytest.approx(value, rel=1e-12)
            assert same, f'{key}: default.yaml {value!r}, its owner {d!r}'


def test_recording_split_limits_are_the_recorders():
    # rosbag2's MCAP storage refuses a split size under 1024 B; the run refuses it before a
    # start, with the recorder's own reason, as it refuses a badly typed limit.
    with pytest.raises(ValueError, match='recorder node: max_bag_size = 100 B is under the '
                       'minimum split size 1024 B'):
        config.load_config(None, {'recording': {'max_bag_size': 100}})
    assert config.validate(config.merge(config.load_config(), {
        'recording': {'max_bag_size': 1024}})) == []
    reasons = config.validate(config.merge(config.load_config(), {
        'recording': {'max_bag_size': 1.5e6, 'max_bag_duration': 'long', 'rotate': 1}}))
    assert sorted(reasons) == [
        'recording.max_bag_duration must be a finite number of seconds (got \'long\')',
        'recording.max_bag_size must be an integer number of bytes (got 1500000.0)',
        'unknown key recording.rotate'], reasons
    from tuna_bringup import graph
    cfg = config.load_config(None, {'recording': {'max_bag_size': 1024,
                                                  'max_bag_duration': 2.5}})
    rec = next(n for n in graph.graph_nodes(cfg, '/tmp/x.mcap') if n.name == 'recorder')
    assert (rec.params['max_bag_size'], rec.params['max_bag_duration']) == (1024, 2.5)
