"""Run configuration: defaults (config/default.yaml), a user file, then flags; validated.

ROS-free. ``load_config`` returns a plain dict; ``validate`` lists every problem found: the
configuration's own (types, keys, what the launcher alone uses) and every value a node of the
graph would refuse, asked of the nodes' own parameter specs (``<package>.node_params``, which
the nodes declare their parameters from) with the parameters the launcher would hand them.
"""

import copy
import math
import os
import re
from typing import Any, Dict, List, Optional

from tuna_common import constants
from tuna_cpg import node_params as cpg_params, schedule as schedule_mod
from tuna_description import node_params as state_publisher_params
from tuna_joint_control import node_params as controller_params
from tuna_joint_control.hbridge import TIMINGS as BOARD_TIMINGS
from tuna_joint_control.protocol import N_JOINTS as BOARD_JOINTS
from tuna_sim import node_params as sim_params
import yaml

from . import node_params as recorder_params

BACKENDS = ('sim', 'hbridge')
# The choices are the nodes' own.
DRIVE_MODES = cpg_params.CPG['drive_mode'].choices
JOINT_MODES = sim_params.SIM['joints'].choices
ENVS = sim_params.SIM['env'].choices
FIN_JOINTS = sim_params.SIM['fin_joint'].choices
TIMINGS = sim_params.SIM['timing'].choices
CONTROL_MODES = controller_params.CONTROLLER['mode'].choices
ESTIMATORS = controller_params.CONTROLLER['estimator'].choices
# The cpg's modes but yaw_rate (the run has no yaw rate target).
HEADING_MODES = ('off', 'heading')
# What the live view may let its clients do (view_core.CAPABILITIES; none by default).
VIEW_CAPABILITIES = ('client_publish', 'parameters')
JOINT_LIMIT = constants.JOINT_STOP_RAD  # rad, the joint stops
MAX_DURATION_S = 3600.0  # s, the longest run with an end (0: no end, until stopped)
# Top-level mappings a config may carry that the launcher does not use: what made the file
# (tuna optimize's best.yaml: the objective and the figures it measured, tuna_sim.optimize).
NOTE_KEYS = ('optimizer',)

# Each node of the graph with a parameter table: its specs and its checks across parameters.
NODE_PARAMS = {
    ('tuna_sim', 'sim'): (sim_params.SIM, sim_params.problems),
    ('tuna_cpg', 'cpg'): (cpg_params.CPG, cpg_params.problems),
    ('tuna_joint_control', 'joint_controller'): (controller_params.CONTROLLER, None),
    ('tuna_joint_control', 'hbridge_bridge'): (controller_params.HBRIDGE,
                                               controller_params.hbridge_problems),
    ('tuna_description', 'state_publisher'): (state_publisher_params.STATE_PUBLISHER,
                                              state_publisher_params.problems),
    ('tuna_bringup', 'recorder'): (recorder_params.RECORDER, recorder_params.problems),
}


def default_config_path() -> str:
    try:
        from ament_index_python.packages import get_package_share_directory
        path = os.path.join(get_package_share_directory('tuna_bringup'), 'config',
                            'default.yaml')
        if os.path.isfile(path):
            return path
    except (ImportError, LookupError):
        pass
    return os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                        'config', 'default.yaml')


def merge(base: Dict[str, Any], over: Dict[str, Any]) -> Dict[str, Any]:
    """Recursive dict merge; ``over`` wins. Unknown keys are kept (validate reports them)."""
    out = copy.deepcopy(base)
    for k, v in (over or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def load_yaml(path: str) -> Dict[str, Any]:
    try:
        with open(path, encoding='utf-8') as f:
            data = yaml.safe_load(f)
    except OSError as exc:
        raise ValueError(f'cannot read config {path}: {exc.strerror}') from None
    except yaml.YAMLError as exc:
        raise ValueError(f'config {path} is not valid YAML: {exc}') from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f'config {path} must be a mapping')
    return data


def load_config(user_file: Optional[str] = None,
                overrides: Optional[Dict[str, Any]] = None) -> Dict[str, Any]:
    cfg = load_yaml(default_config_path())
    if user_file:
        cfg = merge(cfg, load_yaml(user_file))
    if overrides:
        cfg = merge(cfg, overrides)
    problems = validate(cfg)
    if problems:
        raise ValueError('invalid configuration:\n  - ' + '\n  - '.join(problems))
    return cfg


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def validate(cfg: Dict[str, Any]) -> List[str]:
    """Every reason the configuration is refused (empty: valid): its own checks, then what
    the nodes the launcher would start would refuse of the parameters it would give them."""
    p: List[str] = []
    ref = load_yaml(default_config_path())
    for key in cfg:
        if key in NOTE_KEYS:
            if not isinstance(cfg[key], dict):
                p.append(f'{key} must be a mapping (a note the launcher does not use)')
        elif key not in ref:
            p.append(f'unknown key {key!r}')
    for sect in ('gait', 'sim', 'controller', 'cpg'):
        if not isinstance(cfg.get(sect), dict):
            p.append(f'{sect} must be a mapping')
            return p
        for key in cfg[sect]:
            if key not in ref[sect]:
                p.append(f'unknown key {sect}.{key}')
    # Keys without the type the launcher needs to build the nodes' parameters: the nodes are
    # asked with their defaults instead (and their reasons about them left out).
    bad: List[str] = []

    def choice(path: str, value: Any, options) -> None:
        if value not in options:
            p.append(f'{path} must be one of {", ".join(options)} (got {value!r})')
            bad.append(path)

    def number(path: str, value: Any, lo: Optional[float] = None, hi: Optional[float] = None,
               open_lo: bool = False) -> None:
        if not _num(value):
            p.append(f'{path} must be a finite number (got {value!r})')
            bad.append(path)
        elif lo is not None and hi is not None and (
                value < lo or value > hi or (open_lo and value == lo)):
            p.append(f'{path} = {value} is outside {"(" if open_lo else "["}{lo}, {hi}]')

    # What the launcher alone uses.
    # 0: until stopped (Ctrl-C or tuna stop).
    number('duration', cfg.get('duration'), 0.0, MAX_DURATION_S)
    if not isinstance(cfg.get('seed'), int) or isinstance(cfg.get('seed'), bool):
        p.append('seed must be an integer')
        bad.append('seed')
    choice('backend', cfg.get('backend'), BACKENDS)
    ns = cfg.get('namespace')
    if not isinstance(ns, str) or not _NAMESPACE.fullmatch(ns):
        p.append('namespace must be absolute, of names of letters, digits and _ not starting '
                 f'with a digit, like /tuna (got {ns!r})')
        bad.append('namespace')
    dom = cfg.get('domain_id')
    if dom is not None and (not isinstance(dom, int) or not 0 <= dom <= 232):
        p.append(f'domain_id must be an integer in [0, 232] (got {dom!r})')
    name = cfg.get('name')
    if not isinstance(name, str) or '/' in name or name in ('.', '..'):
        p.append(f'name must be a plain folder name (got {name!r})')
    if not isinstance(cfg.get('port'), str):
        p.append(f'port must be a device path (got {cfg.get("port")!r})')
        bad.append('port')
    choice('board_timing', cfg.get('board_timing'), BOARD_TIMINGS)
    if not isinstance(cfg.get('compose'), bool):
        p.append(f'compose must be true or false (got {cfg.get("compose")!r})')
    if not isinstance(cfg.get('rearm_after_fault'), bool):
        p.append(f'rearm_after_fault must be true or false (got {cfg.get("rearm_after_fault")!r})')

    # The types the nodes' parameters are built from; their ranges are the nodes' (below).
    g, s, c, cp = cfg['gait'], cfg['sim'], cfg['controller'], cfg['cpg']
    number('gait.frequency', g.get('frequency'))
    number('gait.phase_lag_pi', g.get('phase_lag_pi'))
    choice('gait.drive_mode', g.get('drive_mode'), DRIVE_MODES)
    amps, offs = g.get('amplitudes'), g.get('offsets')
    if not isinstance(amps, list) or not amps or not all(_num(a) for a in amps):
        p.append('gait.amplitudes must be a list of numbers (rad), one per joint')
        bad.extend(('gait.amplitudes', 'gait.offsets'))
    elif not isinstance(offs, list) or len(offs) != len(amps) or not all(_num(o) for o in offs):
        p.append('gait.offsets must be a list of numbers (rad), as many as amplitudes')
        bad.extend(('gait.amplitudes', 'gait.offsets'))
    choice('sim.joints', s.get('joints'), JOINT_MODES)
    choice('sim.env', s.get('env'), ENVS)
    choice('sim.fin_joint', s.get('fin_joint', 'rigid'), FIN_JOINTS)
    choice('sim.timing', s.get('timing'), TIMINGS)
    for key in ('command_delay', 'bus_voltage', 'control_rate', 'dt'):
        number(f'sim.{key}', s.get(key, 0.0))
    choice('controller.mode', c.get('mode'), CONTROL_MODES)
    choice('controller.estimator', c.get('estimator'), ESTIMATORS)
    number('cpg.convergence_time', cp.get('convergence_time'))
    choice('cpg.heading_mode', cp.get('heading_mode'), HEADING_MODES)
    number('cpg.heading_target', cp.get('heading_target'))
    _validate_view(cfg.get('view'), ref['view'], p)
    bad.extend(_validate_recording(cfg.get('recording'), ref['recording'], p))
    _validate_realtime(cfg.get('realtime'), ref['realtime'], p)
    if _validate_schedule(cfg, ref, p):
        bad.append('schedule')
    good = copy.deepcopy(cfg)
    good['view'] = ref['view']
    if not isinstance(good.get('recording'), dict):
        good['recording'] = ref['recording']
    for path in bad:
        *sects, key = path.split('.')
        at, default = good, ref
        for sect in sects:
            at, default = at[sect], default[sect]
        at[key] = default[key]
    p.extend(why for why in node_problems(good)
             if not any(why.startswith(path + ':') or why.startswith(path + ' (')
                        for path in bad))
    return p


_NAMESPACE = re.compile(r'/|(/[A-Za-z_][A-Za-z0-9_]*)+')


def node_problems(cfg: Dict[str, Any]) -> List[str]:
    """What the nodes of the graph would refuse of the parameters the launcher would give
    them (tuna_bringup.graph.graph_nodes), each reason once, named by the configuration
    key it comes from."""
    from .graph import CONFIG_SOURCE, graph_nodes  # the graph imports this module
    out: List[str] = []
    for node in graph_nodes(cfg, 'run.mcap'):
        params = dict(node.params)
        specs, across = NODE_PARAMS.get((node.package, node.executable), ({}, None))
        if node.executable == 'hbridge_bridge' and params['n_joints'] != BOARD_JOINTS:
            out.append(f'gait.amplitudes: the board has {BOARD_JOINTS} joints '
                       f'(got {params.pop("n_joints")} amplitudes)')
        for key, value in params.items():
            spec = specs.get(key)
            why = spec.problem(value) if spec is not None else ''
            if why:
                source = CONFIG_SOURCE.get(key, key)
                out.append(f'{source}: the {node.executable} node\'s {key} {why}')
        if across is not None:
            out.extend(f'{node.executable} node: {why}' for why in across(params))
    return list(dict.fromkeys(out))


def _validate_realtime(v: Any, ref: Dict[str, Any], p: List[str]) -> None:
    if not isinstance(v, dict):
        p.append('realtime must be a mapping')
        return
    p.extend(f'unknown key realtime.{key}' for key in v if key not in ref)
    prio = v.get('priority')
    if not isinstance(prio, int) or isinstance(prio, bool) or not 0 <= prio <= 99:
        p.append(f'realtime.priority must be an integer in [0, 99] (got {prio!r})')
    cpus = v.get('cpus')
    n = os.cpu_count() or 1
    if not isinstance(cpus, list) or any(not isinstance(c, int) or isinstance(c, bool)
                                         or not 0 <= c < n for c in cpus):
        p.append(f'realtime.cpus must be a list of CPU numbers in [0, {n - 1}] (got {cpus!r})')


def _validate_recording(v: Any, ref: Dict[str, Any], p: List[str]) -> List[str]:
    """The recording section's own checks (its ranges are the recorder's, node_problems);
    returns the keys without the type the launcher needs."""
    if not isinstance(v, dict):
        p.append('recording must be a mapping')
        return []
    p.extend(f'unknown key recording.{key}' for key in v if key not in ref)
    bad = []
    size = v.get('max_bag_size')
    if not isinstance(size, int) or isinstance(size, bool):
        p.append(f'recording.max_bag_size must be an integer number of bytes (got {size!r})')
        bad.append('recording.max_bag_size')
    if not _num(v.get('max_bag_duration')):
        p.append('recording.max_bag_duration must be a finite number of seconds '
                 f'(got {v.get("max_bag_duration")!r})')
        bad.append('recording.max_bag_duration')
    return bad


def _validate_view(v: Any, ref: Dict[str, Any], p: List[str]) -> None:
    if not isinstance(v, dict):
        p.append('view must be a mapping')
        return
    p.extend(f'unknown key view.{key}' for key in v if key not in ref)
    if not isinstance(v.get('enabled'), bool):
        p.append(f'view.enabled must be true or false (got {v.get("enabled")!r})')
    host = v.get('host')
    if not isinstance(host, str) or not host.strip() or any(c.isspace() for c in host):
        p.append(f'view.host must be a host name or address (got {host!r})')
    port = v.get('port')
    if not isinstance(port, int) or isinstance(port, bool) or not 0 <= port <= 65535:
        p.append(f'view.port must be an integer in [0, 65535] (got {port!r})')
    allow = v.get('allow', [])
    if not isinstance(allow, list) or any(a not in VIEW_CAPABILITIES for a in allow):
        p.append(f'view.allow must be a list of {", ".join(VIEW_CAPABILITIES)} (got {allow!r})')


# A schedule entry's gait keys in the configuration's units -> the cpg node's.
_SCHEDULE_GAIT = {'frequency': ('frequency', 1.0), 'phase_lag_pi': ('phase_lag', math.pi),
                  'amplitudes': ('amplitudes', None), 'offsets': ('offsets', None),
                  'drive_mode': ('drive_mode', None)}


def schedule_node_entries(schedule: Any) -> Any:
    """The configuration's schedule in the cpg node's units (phase_lag_pi -> phase_lag rad);
    what is not a well-formed entry is passed on as it is, for the checks to name."""
    if not isinstance(schedule, list):
        return schedule
    out = []
    for item in schedule:
        if isinstance(item, dict) and isinstance(item.get('gait'), dict):
            gait = {}
            for key, value in item['gait'].items():
                name, scale = _SCHEDULE_GAIT.get(key, (key, None))
                gait[name] = value * scale if scale is not None and _num(value) else value
            item = dict(item, gait=gait)
        out.append(item)
    return out


def schedule_json(cfg: Dict[str, Any]) -> str:
    """The cpg node's schedule parameter ('' for none) from a valid configuration."""
    entries, _ = schedule_mod.parse(schedule_node_entries(cfg.get('schedule') or []))
    return schedule_mod.to_json(entries)


def _validate_schedule(cfg: Dict[str, Any], ref: Dict[str, Any], p: List[str]) -> bool:
    """The schedule's own form (keys, types, its end); the gaits it leads to are the cpg's to
    check (node_problems). True if it is too malformed to hand the node."""
    sched = cfg.get('schedule', [])
    if sched is None:
        return False
    if not isinstance(sched, list):
        p.append(f'schedule must be a list of entries (got {sched!r})')
        return True
    before = len(p)
    for i, item in enumerate(sched, 1):
        if isinstance(item, dict) and isinstance(item.get('gait'), dict):
            p.extend(f'schedule entry {i}: unknown gait key {k!r} (known: '
                     f'{", ".join(_SCHEDULE_GAIT)})' for k in item['gait']
                     if k not in _SCHEDULE_GAIT)
    if len(p) > before:
        return True
    entries, why = schedule_mod.parse(schedule_node_entries(sched))
    p.extend(why)
    duration = cfg.get('duration')
    if _num(duration) and duration > 0:
        p.extend(f'schedule entry {i} (at {e.at:g} s): not before the end of the run '
                 f'(duration {duration:g} s)' for i, e in enumerate(entries, 1)
                 if e.at >= duration)
    return bool(why)


def n_joints(cfg: Dict[str, Any]) -> int:
    return len(cfg['gait']['amplitudes'])


def parse_list(text: str, what: str) -> List[float]:
    """'0.26,0.26,0.12' -> [0.26, 0.26, 0.12] with a clear error."""
    try:
        vals = [float(x) for x in text.split(',') if x.strip()]
    except ValueError:
        raise ValueError(f'{what} must be comma-separated numbers (got {text!r})') from None
    if not vals:
        raise ValueError(f'{what} is empty')
    return vals
