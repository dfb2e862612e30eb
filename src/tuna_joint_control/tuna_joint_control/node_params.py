"""Parameters of the joint controller node (tuna_joint_control.controller_node) and of the
H-bridge bridge (hbridge_node) as data, ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs, every value the node would
refuse. The outer gains' defaults depend on the estimator (:func:`default_outer_gains`):
the specs hold those of the default one.
"""

import math
from typing import Any, Dict, List

from tuna_common import constants as c, names
from tuna_common.spec import ParamSpec, table

from . import protocol as p
from .controller import default_outer_gains, ServoGains
from .hbridge import (Calibration, DEFAULT_TIMING, INITIAL_STATES, REARM_AFTER_FAULT,
                      TIMINGS)

_OUTER = default_outer_gains('fast', math.inf)

CONTROLLER = table((
    ParamSpec('joint_index', 1, 'joint this controller drives (1 = head)', 1, 32),
    ParamSpec('mode', 'open_loop',
              'open_loop: servo on the CPG reference; closed_loop: FFT + PID on top',
              choices=('open_loop', 'closed_loop')),
    ParamSpec('estimator', 'fast', 'swing estimator', choices=('fast', 'paper')),
    ParamSpec('bus_voltage', c.BUS_VOLTAGE_V, 'limit of the commanded coil voltage',
              *c.BUS_VOLTAGE_RANGE_V, unit='V'),
    ParamSpec('stale_timeout', 0.1,
              'joint-state age (ROS time) after which the coil is switched off', 0.001, 10.0,
              unit='s'),
    ParamSpec('swing_loop', 'gait',
              'closed_loop swing correction: gait (all joints together in the cpg, '
              'swing_correction) or joint (per-joint PI here)', choices=('gait', 'joint')),
    ParamSpec('pairing', 'exact',
              'exact: same-stamp pairs (lockstep); latest: every joint state with the newest '
              'reference (wall time)', choices=('exact', 'latest')),
    ParamSpec('servo_kp', ServoGains.kp, 'inner servo: volts per rad of angle error',
              0.0, 500.0, unit='V/rad'),
    ParamSpec('servo_kd', ServoGains.kd, 'inner servo: volts per rad/s of velocity error',
              0.0, 20.0, unit='V s/rad'),
    ParamSpec('ff_velocity', ServoGains.ff_velocity,
              'feed-forward on the reference velocity (back-EMF)', 0.0, 5.0, unit='V s/rad'),
    ParamSpec('ff_accel', ServoGains.ff_accel,
              'feed-forward on the reference acceleration (inertia)', 0.0, 1.0,
              unit='V s^2/rad'),
    ParamSpec('outer_kp', _OUTER.kp,
              'amplitude/offset/quadrature PID: proportional gain (rad of correction per rad '
              'of error)', 0.0, 5.0),
    ParamSpec('outer_ti', _OUTER.ti, 'amplitude/offset/quadrature PID: integral time',
              0.001, 1000.0, unit='s'),
    ParamSpec('coils_enabled', True,
              'false: every coil command is 0 V with the coil disabled (the launcher sets it '
              'first when the run ends: coils off before the graph stops)', read_only=False),
))

# The H-bridge bridge (tuna_joint_control.hbridge_node), a lifecycle node.
HBRIDGE = table((
    ParamSpec('n_joints', 3, f'number of joints (the board has {p.N_JOINTS} bridges)',
              p.N_JOINTS, p.N_JOINTS),
    ParamSpec('port', '/dev/ttyUSB0', 'serial device of the board'),
    ParamSpec('frame_prefix', '', "prefix of the frame ids ('' or e.g. 'fish2/')"),
    ParamSpec('baud', p.DEFAULT_BAUD, 'baud rate', 9600, 4_000_000),
    ParamSpec('telemetry_rate', 100, 'telemetry rate asked of the board', 10, 1000,
              unit='Hz'),
    ParamSpec('command_timeout', 0.1, 'coil-command age after which a joint is switched off',
              0.01, 1.0, unit='s'),
    ParamSpec('board_watchdog', 0.1, 'silence after which the board cuts the coils on its own',
              0.01, 1.0, unit='s'),
    ParamSpec('max_voltage', c.BUS_VOLTAGE_V, 'limit of every commanded coil voltage',
              0.0, p.MAX_VOLTAGE_WIRE, unit='V'),
    ParamSpec('max_current', 12.0, 'coil current at which the board cuts', 0.0, 32.767,
              unit='A'),
    ParamSpec('ground_truth', True, 'ask for ground truth (emulator) and publish odom'),
    ParamSpec('reconnect_min', 0.05, 'first reconnect delay', 0.01, 10.0, unit='s'),
    ParamSpec('reconnect_max', 1.0, 'longest reconnect delay', 0.01, 60.0, unit='s'),
    ParamSpec('link_timeout', 0.5, 'silence of the board after which the port is reopened',
              0.05, 10.0, unit='s'),
    ParamSpec('hall_zero_counts', [p.HALL_ZERO] * p.N_JOINTS,
              'Hall count of each straight joint'),
    ParamSpec('joint_direction', [1.0] * p.N_JOINTS, 'sign of each Hall sensor (+1 or -1)'),
    ParamSpec('gyro_lsb', Calibration.gyro_lsb, 'gyro scale', 1e-9, 1.0,
              unit='rad/s per count'),
    ParamSpec('accel_lsb', Calibration.accel_lsb, 'accelerometer scale', 1e-9, 1.0,
              unit='m/s^2 per count'),
    ParamSpec('gyro_bias', [0.0, 0.0, 0.0], 'gyro bias x, y, z', unit='rad/s'),
    ParamSpec('accel_bias', [0.0, 0.0, 0.0], 'accelerometer bias x, y, z', unit='m/s^2'),
    ParamSpec('timing', DEFAULT_TIMING,
              'realtime (the fish: wall time, board stamps) or lockstep (a board on simulated '
              'time: /clock from it, one answer per step)', choices=TIMINGS),
    ParamSpec('duration', 0.0, 'lockstep: board time from which no step is answered; 0: never',
              0.0, 1e6, unit='s'),
    ParamSpec('autostart', True, 'lockstep: publish the steps at once (else from hbridge/start)'),
    ParamSpec('initial_state', 'unconfigured',
              'lifecycle state the node takes by itself at start (else a manager, the '
              'launcher or tuna arm, drives it)', choices=INITIAL_STATES),
    ParamSpec('configure_timeout', 5.0,
              'configure (the handshake) and activate (fresh telemetry) fail if not done '
              'within this', 0.1, 60.0, unit='s'),
    ParamSpec('rearm_after_fault', REARM_AFTER_FAULT,
              'arm again by itself after a fault disarmed it, once the board is back and '
              'configured'),
    ParamSpec('rearm_delay', 0.5, 'time after a fault before arming again', 0.0, 60.0,
              unit='s'),
))


def calibration(values: Dict[str, Any]) -> Calibration:
    """The bridge's sensor calibration from its parameters (defaults for those not given)."""
    v = {k: values.get(k, HBRIDGE[k].default) for k in (
        'hall_zero_counts', 'joint_direction', 'gyro_lsb', 'accel_lsb', 'gyro_bias',
        'accel_bias')}
    return Calibration(list(v['hall_zero_counts']), [float(d) for d in v['joint_direction']],
                       v['gyro_lsb'], v['accel_lsb'], list(v['gyro_bias']),
                       list(v['accel_bias']))


def hbridge_problems(values: Dict[str, Any]) -> List[str]:
    """What the bridge refuses beyond each parameter's own range: a bad frame prefix, a
    reconnect delay range upside down, a calibration it cannot use."""
    out = []
    prefix = values.get('frame_prefix', '')
    why = names.frame_prefix_problem(prefix) if isinstance(prefix, str) else ''
    if why:
        out.append(why)
    lo = values.get('reconnect_min', HBRIDGE['reconnect_min'].default)
    hi = values.get('reconnect_max', HBRIDGE['reconnect_max'].default)
    if hi < lo:
        out.append(f'reconnect_max = {hi!r} must not be below reconnect_min = {lo!r}')
    try:
        problems = calibration(values).problems()
    except (TypeError, ValueError) as exc:
        problems = [str(exc)]
    if problems:
        out.append('calibration refused: ' + '; '.join(problems))
    return out
