"""The graph `tuna run` starts, as data (ROS-free): its nodes with the parameters the launcher
hands each (from the run configuration), the publishers and subscribers every topic must
have matched before the run starts, and the parameter file the processes read.
"""

from dataclasses import dataclass
import math
from typing import Dict, List, Tuple

import yaml

from tuna_common import names

from . import config as config_mod

COMPOSED = 'graph'   # the process name (and log) of the nodes composed into one (compose: true)
# Each node executable's class, for the composed process (tuna_common.compose).
NODE_CLASSES = {
    'sim': 'tuna_sim.sim_node:SimNode',
    'hbridge_bridge': 'tuna_joint_control.hbridge_node:HBridgeNode',
    'state_publisher': 'tuna_description.state_publisher_node:StatePublisher',
    'cpg': 'tuna_cpg.cpg_node:CpgNode',
    'joint_controller': 'tuna_joint_control.controller_node:JointControllerNode',
}


@dataclass
class NodeSpec:
    name: str
    package: str
    executable: str
    params: Dict


# The configuration key each node parameter the launcher sets comes from (graph_nodes), to
# name it in a refusal (config.node_problems).
CONFIG_SOURCE = {
    'n_joints': 'gait.amplitudes (one per joint)',
    'joint_index': 'gait.amplitudes (one per joint)',
    'joints': 'sim.joints', 'env': 'sim.env', 'correction_prior_env': 'sim.env',
    'fin_joint': 'sim.fin_joint', 'command_delay': 'sim.command_delay',
    'bus_voltage': 'sim.bus_voltage', 'max_voltage': 'sim.bus_voltage',
    'timing': 'sim.timing', 'control_rate': 'sim.control_rate', 'rate': 'sim.control_rate',
    'telemetry_rate': 'sim.control_rate', 'dt': 'sim.dt', 'duration': 'duration',
    'seed': 'seed', 'frame_prefix': 'namespace', 'port': 'port',
    'convergence_time': 'cpg.convergence_time', 'heading_mode': 'cpg.heading_mode',
    'heading_target': 'cpg.heading_target', 'swing_correction': 'controller.mode',
    'frequency': 'gait.frequency', 'phase_lag': 'gait.phase_lag_pi',
    'amplitudes': 'gait.amplitudes', 'offsets': 'gait.offsets', 'drive_mode': 'gait.drive_mode',
    'mode': 'controller.mode', 'estimator': 'controller.estimator', 'pairing': 'backend',
    'schedule': 'schedule',
    'max_bag_size': 'recording.max_bag_size', 'max_bag_duration': 'recording.max_bag_duration',
    'rearm_after_fault': 'rearm_after_fault',
}


def board_lockstep(cfg: Dict) -> bool:
    """The board backend on a lockstep board (the emulator's --timing lockstep)."""
    return cfg['backend'] == 'hbridge' and cfg.get('board_timing') == 'lockstep'


def simulated_time(cfg: Dict) -> bool:
    """The graph runs on /clock: from the simulator, or from a lockstep board's time. With the
    fish's board (real time) it runs on wall time, the board's stamps mapped to it."""
    return cfg['backend'] == 'sim' or board_lockstep(cfg)


def graph_nodes(cfg: Dict, mcap_path: str) -> List[NodeSpec]:
    """The processes of a run and their parameters."""
    n = config_mod.n_joints(cfg)
    g, s, c = cfg['gait'], cfg['sim'], cfg['controller']
    sim_time = {'use_sim_time': simulated_time(cfg)}
    gait = {'frequency': float(g['frequency']), 'phase_lag': float(g['phase_lag_pi']) * math.pi,
            'amplitudes': [float(a) for a in g['amplitudes']],
            'offsets': [float(o) for o in g['offsets']], 'drive_mode': g['drive_mode']}
    prefix = names.frame_prefix(cfg['namespace'])
    nodes = []
    if cfg['backend'] == 'sim':
        nodes.append(NodeSpec('sim', 'tuna_sim', 'sim', {
            'n_joints': n, 'joints': s['joints'], 'env': s['env'],
            'fin_joint': s.get('fin_joint', 'rigid'),
            'command_delay': float(s.get('command_delay', 0.002)),
            'bus_voltage': float(s['bus_voltage']), 'timing': s['timing'],
            'control_rate': float(s['control_rate']), 'dt': float(s['dt']),
            'duration': float(cfg['duration']), 'seed': int(cfg['seed']), 'autostart': False,
            'frame_prefix': prefix, 'start_publishers_inputs': 1,
            **{f'start_subscribers_{SIM_OUTPUTS[k]}': len(subs) for k, (_, subs)
               in expected_graph(cfg).items() if k in SIM_OUTPUTS}}))
    else:
        lockstep = {'duration': float(cfg['duration']), 'autostart': False,
                    'start_publishers_inputs': 1,
                    **{f'start_subscribers_{SIM_OUTPUTS[k]}': len(subs) for k, (_, subs)
                       in expected_graph(cfg).items() if k in SIM_OUTPUTS}
                    } if board_lockstep(cfg) else {}
        nodes.append(NodeSpec('hbridge', 'tuna_joint_control', 'hbridge_bridge', {
            'n_joints': n, 'port': str(cfg['port']), 'frame_prefix': prefix,
            'telemetry_rate': int(round(float(s['control_rate']))),
            'max_voltage': min(float(s['bus_voltage']), 32.767),
            'timing': cfg.get('board_timing', 'realtime'),
            'rearm_after_fault': bool(cfg.get('rearm_after_fault', True)), **lockstep}))
    # Odometry with every joint state: from the simulator, or the lockstep board (the
    # emulator, whose ground truth completes each step).
    nodes.append(NodeSpec('state_publisher', 'tuna_description', 'state_publisher', dict(
        sim_time, n_joints=n, fin_joint=s.get('fin_joint', 'rigid'),
        frame_prefix=prefix, odometry=simulated_time(cfg))))
    nodes.append(NodeSpec('cpg', 'tuna_cpg', 'cpg', dict(
        sim_time, n_joints=n, rate=float(s['control_rate']),
        convergence_time=float(cfg['cpg']['convergence_time']),
        heading_mode=cfg['cpg']['heading_mode'],
        heading_target=float(cfg['cpg']['heading_target']),
        swing_correction=c['mode'] == 'closed_loop',
        correction_prior_env=s['env'], schedule=config_mod.schedule_json(cfg), **gait)))
    for i in range(1, n + 1):
        nodes.append(NodeSpec(f'joint{i}_controller', 'tuna_joint_control', 'joint_controller',
                              dict(sim_time, joint_index=i, mode=c['mode'],
                                   estimator=c['estimator'],
                                   pairing='exact' if simulated_time(cfg) else 'latest',
                                   bus_voltage=float(s['bus_voltage']))))
    rec = cfg.get('recording') or {}
    nodes.append(NodeSpec('recorder', 'tuna_bringup', 'recorder', dict(
        sim_time, output=mcap_path, max_bag_size=int(rec.get('max_bag_size', 0)),
        max_bag_duration=float(rec.get('max_bag_duration', 0.0)))))
    v = cfg.get('view') or {}
    if v.get('enabled'):
        # The live Foxglove view (docs/view.md); the graph does not wait for it.
        # sim_time, not use_sim_time: the view reads /clock from its data (view_node.py).
        nodes.append(NodeSpec('view', 'tuna_bringup', 'view', dict(
            sim_time=sim_time['use_sim_time'], host=str(v['host']), port=int(v['port']),
            **{cap: cap in (v.get('allow') or []) for cap in config_mod.VIEW_CAPABILITIES})))
    return nodes


# The simulator's outputs, by their keys in expected_graph; the simulator starts only when
# each has matched the subscribers the graph should have (start_subscribers_<name>).
SIM_OUTPUTS = {'/clock': 'clock', 'joint_states': 'joint_states', 'imu': 'imu',
               'odom': 'odom'}


def expected_graph(cfg: Dict) -> Dict[str, Tuple[set, set]]:
    """topic (relative to the namespace, or absolute) -> (publisher nodes, subscriber nodes)."""
    n = config_mod.n_joints(cfg)
    ctrls = {f'joint{i}_controller' for i in range(1, n + 1)}
    rec = {'recorder'}
    hb = cfg['backend'] == 'hbridge'
    ideal = cfg['sim']['joints'] == 'ideal' and not hb
    src = {'hbridge'} if hb else {'sim'}   # the node that stands for the fish
    sp = {'state_publisher'}
    g = {
        'joint_states': (src, ctrls | rec | sp),
        # The cpg integrates the gyro heading from the start, whatever its heading mode.
        'imu': (src, rec | {'cpg'}),
        'odom': (src, rec | {'launcher'} | sp),
        'gait_command': ({'launcher'}, {'cpg'} | rec),
        'active_gait': ({'cpg'}, rec | sp),
        '/tf': (sp, rec),
        '/tf_static': (sp, rec),
        'robot_description': (sp, rec),
        'markers': (sp, rec),
        'body_markers': (sp, rec),
    }
    g['coil_state'] = (src, rec)   # what the board measures beyond the angles
    g['battery'] = (src, rec)
    if cfg['sim'].get('fin_joint', 'rigid') == 'passive' and not hb:
        g['fin_state'] = ({'sim'}, rec | sp)
    if simulated_time(cfg):
        g['/clock'] = (src, {'cpg'} | ctrls | rec | {'launcher'})
    for i in range(1, n + 1):
        g[f'joint{i}/reference'] = ({'cpg'}, {f'joint{i}_controller'} | rec
                                    | ({'sim'} if ideal else set()))
        # Ideal joints follow the references: the simulator takes no coil commands then.
        g[f'joint{i}/coil_command'] = ({f'joint{i}_controller'},
                                       (set() if ideal else src) | rec)
        g[f'joint{i}/swing_estimate'] = ({f'joint{i}_controller'}, rec | (
            {'cpg'} if cfg['controller']['mode'] == 'closed_loop' else set()))
    return g


def write_params_file(path: str, namespace: str, nodes: List[NodeSpec]) -> None:
    doc = {}
    for spec in nodes:
        doc[f'{namespace}/{spec.name}'] = {'ros__parameters': spec.params}
    with open(path, 'w', encoding='utf-8') as f:
        yaml.safe_dump(doc, f, sort_keys=False)


def process_groups(cfg: Dict, nodes: List[NodeSpec]) -> List[Tuple[str, List[NodeSpec]]]:
    """The processes that run the nodes: one each, or with ``compose: true`` one for every
    node but the recorder (its crash guarantees stay its own) and the view (the graph must not
    wait for it), named :data:`COMPOSED`."""
    groups = [(spec.name, [spec]) for spec in nodes]
    if not cfg.get('compose'):
        return groups
    apart = ('recorder', 'view')
    return [(COMPOSED, [s for s in nodes if s.name not in apart])] + [
        g for g in groups if g[0] in apart]
