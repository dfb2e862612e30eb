"""Parameters of the CPG node (tuna_cpg.cpg_node) as data, ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs, every value the node would
refuse (and the gait as a whole through :func:`problems`, as the node does).
"""

import math
from typing import Any, Dict, List, Tuple

from tuna_common import constants as c, names
from tuna_common.spec import ParamSpec, table

from . import schedule
from .cpg import CpgConfig, GaitCommand, GaitLimits, validate_command
from .heading import HeadingControllerConfig
from .pipeline import HEADING_MODES, PipelineConfig
from .swing_corrector import SwingCorrectorConfig
from .swing_prior import ENVIRONMENTS, priors

CPG = table((
    ParamSpec('n_joints', 3, 'number of joints', 1, 32),
    ParamSpec('rate', c.CONTROL_RATE_HZ, 'reference rate', 1.0, 1000.0, unit='Hz'),
    ParamSpec('convergence_time', 0.5, 'settling time of a change of command', 0.01, 10.0,
              unit='s'),
    ParamSpec('joint_limit', c.JOINT_STOP_RAD, 'joint stop, |offset| + amplitude <= it',
              0.01, 1.5, unit='rad'),
    ParamSpec('frequency', c.FIG17_FREQUENCY_HZ, 'swing frequency',
              0.0, GaitLimits.max_frequency_hz, unit='Hz', read_only=False),
    ParamSpec('phase_lag', c.FIG17_PHASE_LAG_PI * math.pi,
              'lag of each joint behind the previous one', 0.0, GaitLimits.max_phase_lag_rad,
              unit='rad', read_only=False),
    ParamSpec('amplitudes', list(c.FIG17_AMPLITUDES_RAD), 'swing amplitude per joint',
              unit='rad', read_only=False),
    ParamSpec('offsets', [0.0, 0.0, 0.0], 'zero offset per joint', unit='rad',
              read_only=False),
    ParamSpec('drive_mode', 'cruise', 'coil drive mode', choices=names.DRIVE_MODES,
              read_only=False),
    ParamSpec('swing_correction', False,
              "correct the references from all joints' swing estimates (with the "
              'controllers in closed_loop, swing_loop gait)'),
    ParamSpec('correction_gain', SwingCorrectorConfig.gain,
              'swing corrector: Newton step fraction per update', 0.0, 1.0),
    ParamSpec('correction_settle_periods', SwingCorrectorConfig.settle_periods,
              'swing corrector: swing periods to wait after a step', 0.0, 20.0),
    ParamSpec('correction_max', SwingCorrectorConfig.max_correction_rad,
              "swing corrector: bound on each joint's complex correction", 0.0, 1.5,
              unit='rad'),
    ParamSpec('estimate_delay', PipelineConfig.estimate_delay_s,
              'swing estimates are used this long after their stamp, in stamp order, so the '
              'result does not depend on when DDS delivers them', 0.0, 1.0, unit='s'),
    ParamSpec('correction_prior_env', 'water',
              'swing corrector: the environment its identified prior is for (the joints carry '
              'the fluid load in water, none in air on the pivot)', choices=ENVIRONMENTS),
    ParamSpec('heading_mode', 'off',
              'off, heading (hold heading_target) or yaw_rate (hold yaw_rate_target): the '
              'head gyro closes the loop by biasing every zero offset',
              choices=HEADING_MODES, read_only=False),
    ParamSpec('heading_target', 0.0,
              'heading to hold, relative to the heading at the start (the gyro gives no '
              'absolute heading)', -math.pi, math.pi, unit='rad', read_only=False),
    ParamSpec('yaw_rate_target', 0.0, 'yaw rate to hold', -2.0, 2.0, unit='rad/s',
              read_only=False),
    ParamSpec('turn_sign', HeadingControllerConfig.turn_sign,
              'sign of the yaw rate a positive common offset bias produces', -1.0, 1.0),
    ParamSpec('schedule', '',
              'changes of gait and heading at times since the start, JSON: a list of {"at": '
              's, "gait": {any of frequency, phase_lag, amplitudes, offsets, drive_mode}, '
              '"heading": rad or "off"}, times increasing (tuna_cpg.schedule); applied on '
              "the node's clock; '' for none"),
))


def gait(values: Dict[str, Any]) -> Tuple[CpgConfig, GaitCommand]:
    """The CPG's configuration and its first command, from the node's parameter values (the
    defaults for those not given)."""
    v = {name: spec.default for name, spec in CPG.items()}
    v.update(values)
    limit = v['joint_limit']
    # compiled: the node and the sweep run the same (numba) path; the numpy one is 19x
    # slower in a sweep cell (3.8 s against 0.20 s for 10 s at 3 Hz, closed loop).
    cfg = CpgConfig(n_joints=v['n_joints'], convergence_time_s=v['convergence_time'],
                    joint_limit_rad=limit, amplitude_limit_rad=limit, compiled=True)
    cmd = GaitCommand(v['frequency'], v['phase_lag'], tuple(v['amplitudes']),
                      tuple(v['offsets']), v['drive_mode'])
    return cfg, cmd


def problems(values: Dict[str, Any]) -> List[str]:
    """What the node refuses beyond each parameter's own range: the gait as a whole (one
    amplitude and one offset per joint, each joint within its stop: validate_command) and a
    turn sign other than -1 or +1. A value its own spec refuses is left out (given as the
    default), so a reason is not given twice."""
    ok = {k: v for k, v in values.items() if k in CPG and not CPG[k].problem(v)}
    cfg, cmd = gait(ok)
    out = ['gait: ' + r for r in validate_command(cmd, cfg)]
    if abs(ok.get('turn_sign', 1.0)) != 1.0:
        out.append('turn_sign must be -1 or +1')
    out.extend(schedule_problems(ok.get('schedule', ''), cmd, cfg))
    return out


def schedule_problems(text: str, initial: GaitCommand, cfg: CpgConfig) -> List[str]:
    """Why the node refuses its schedule parameter (tuna_cpg.schedule): malformed entries,
    times not increasing, a gait it leads to that the CPG would refuse."""
    entries, out = schedule.from_json(text)
    return out + schedule.problems(entries, initial, cfg)


def pipeline_config(values: Dict[str, Any]) -> Tuple[PipelineConfig, GaitCommand]:
    """The gait pipeline and its first command as the cpg node runs them, from its parameter
    values (the defaults for those not given): the node and the sweep's control stack
    (tuna_sim.stack) both build theirs here. The values are taken as checked."""
    v = {name: spec.default for name, spec in CPG.items()}
    v.update(values)
    cfg, cmd = gait(v)
    n = v['n_joints']
    jac, corr = priors(v['correction_prior_env']) if n == 3 else ({}, {})
    return PipelineConfig(
        cpg=cfg, rate_hz=float(v['rate']), swing_correction=bool(v['swing_correction']),
        corrector=SwingCorrectorConfig(
            n_joints=n, gain=v['correction_gain'], settle_periods=v['correction_settle_periods'],
            max_correction_rad=v['correction_max'], prior=jac, correction_prior=corr),
        estimate_delay_s=float(v['estimate_delay']), turn_sign=float(v['turn_sign']),
        heading_mode=v['heading_mode'], heading_target=float(v['heading_target']),
        yaw_rate_target=float(v['yaw_rate_target']),
        schedule=schedule.from_json(v['schedule'])[0]), cmd
