"""Run configuration: defaults (config/default.yaml), a user file, then flags; validated.

ROS-free. ``load_config`` returns a plain dict; ``validate`` lists every problem found.
"""

import copy
import math
import os
from typing import Any, Dict, List, Optional

import yaml

BACKENDS = ('sim', 'hbridge')
DRIVE_MODES = ('cruise', 'burst')
JOINT_MODES = ('em', 'ideal')
ENVS = ('water', 'air-pivot')
FIN_JOINTS = ('rigid', 'passive')
TIMINGS = ('lockstep', 'realtime')
CONTROL_MODES = ('open_loop', 'closed_loop')
ESTIMATORS = ('fast', 'paper')
HEADING_MODES = ('off', 'heading')
# What the live view may let its clients do (view_core.CAPABILITIES; none by default).
VIEW_CAPABILITIES = ('client_publish', 'parameters')
JOINT_LIMIT = 0.6  # rad, the joint stops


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
        raise ValueError('invalid configuration: ' + '; '.join(problems))
    return cfg


def _num(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def validate(cfg: Dict[str, Any]) -> List[str]:
    """Every reason the configuration is refused (empty: valid)."""
    p: List[str] = []
    ref = load_yaml(default_config_path())
    for key in cfg:
        if key not in ref:
            p.append(f'unknown key {key!r}')
    for sect in ('gait', 'sim', 'controller', 'cpg'):
        if not isinstance(cfg.get(sect), dict):
            p.append(f'{sect} must be a mapping')
            return p
        for key in cfg[sect]:
            if key not in ref[sect]:
                p.append(f'unknown key {sect}.{key}')

    def choice(path: str, value: Any, options) -> None:
        if value not in options:
            p.append(f'{path} must be one of {", ".join(options)} (got {value!r})')

    def number(path: str, value: Any, lo: float, hi: float, open_lo: bool = False) -> None:
        if not _num(value):
            p.append(f'{path} must be a finite number (got {value!r})')
        elif value < lo or value > hi or (open_lo and value == lo):
            p.append(f'{path} = {value} is outside {"(" if open_lo else "["}{lo}, {hi}]')

    number('duration', cfg.get('duration'), 0.0, 3600.0, open_lo=True)
    if not isinstance(cfg.get('seed'), int) or isinstance(cfg.get('seed'), bool):
        p.append('seed must be an integer')
    choice('backend', cfg.get('backend'), BACKENDS)
    ns = cfg.get('namespace')
    if not isinstance(ns, str) or not ns.startswith('/') or ns.endswith('/') and ns != '/':
        p.append(f'namespace must be absolute, like /tuna (got {ns!r})')
    dom = cfg.get('domain_id')
    if dom is not None and (not isinstance(dom, int) or not 0 <= dom <= 232):
        p.append(f'domain_id must be an integer in [0, 232] (got {dom!r})')
    name = cfg.get('name')
    if not isinstance(name, str) or '/' in name or name in ('.', '..'):
        p.append(f'name must be a plain folder name (got {name!r})')

    g = cfg['gait']
    number('gait.frequency', g.get('frequency'), 0.0, 8.0)
    number('gait.phase_lag_pi', g.get('phase_lag_pi'), 0.0, 1.0)
    choice('gait.drive_mode', g.get('drive_mode'), DRIVE_MODES)
    amps, offs = g.get('amplitudes'), g.get('offsets')
    if not isinstance(amps, list) or not amps or not all(_num(a) for a in amps):
        p.append('gait.amplitudes must be a list of numbers (rad), one per joint')
    elif not isinstance(offs, list) or len(offs) != len(amps) or not all(_num(o) for o in offs):
        p.append('gait.offsets must be a list of numbers (rad), as many as amplitudes')
    else:
        for i, (a, o) in enumerate(zip(amps, offs), start=1):
            if a < 0:
                p.append(f'gait.amplitudes[{i}] = {a} is negative')
            if abs(o) + a > JOINT_LIMIT:
                p.append(f'joint {i}: |offset| + amplitude = {abs(o) + a:.3f} rad exceeds '
                         f'the joint limit {JOINT_LIMIT} rad')

    s = cfg['sim']
    choice('sim.joints', s.get('joints'), JOINT_MODES)
    choice('sim.env', s.get('env'), ENVS)
    choice('sim.fin_joint', s.get('fin_joint', 'rigid'), FIN_JOINTS)
    number('sim.command_delay', s.get('command_delay', 0.002), 0.0, 0.01)
    choice('sim.timing', s.get('timing'), TIMINGS)
    number('sim.bus_voltage', s.get('bus_voltage'), 0.0, 48.0, open_lo=True)
    number('sim.control_rate', s.get('control_rate'), 10.0, 1000.0)
    number('sim.dt', s.get('dt'), 1e-5, 0.01)
    if _num(s.get('control_rate')) and _num(s.get('dt')) and s['control_rate'] > 0:
        ratio = 1.0 / s['control_rate'] / s['dt']
        if abs(ratio - round(ratio)) > 1e-6:
            p.append('sim.dt must divide the control period 1/sim.control_rate')
    c = cfg['controller']
    choice('controller.mode', c.get('mode'), CONTROL_MODES)
    choice('controller.estimator', c.get('estimator'), ESTIMATORS)
    number('cpg.convergence_time', cfg['cpg'].get('convergence_time'), 0.01, 10.0)
    choice('cpg.heading_mode', cfg['cpg'].get('heading_mode'), HEADING_MODES)
    number('cpg.heading_target', cfg['cpg'].get('heading_target'), -math.pi, math.pi)
    _validate_view(cfg.get('view'), ref['view'], p)
    return p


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
