"""Parameters of the CPG node (tuna_cpg.cpg_node) as data, ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs, every value the node would
refuse (and the gait through :func:`tuna_cpg.cpg.validate_command`, as the node does).
"""

import math

from tuna_common import names
from tuna_common.spec import ParamSpec, table

from .heading import HeadingControllerConfig
from .swing_corrector import SwingCorrectorConfig
from .swing_prior import ENVIRONMENTS

CPG = table((
    ParamSpec('n_joints', 3, 'number of joints', 1, 32),
    ParamSpec('rate', 100.0, 'reference rate', 1.0, 1000.0, unit='Hz'),
    ParamSpec('convergence_time', 0.5, 'settling time of a change of command', 0.01, 10.0,
              unit='s'),
    ParamSpec('joint_limit', 0.6, 'joint stop, |offset| + amplitude <= it', 0.01, 1.5,
              unit='rad'),
    ParamSpec('frequency', 3.0, 'swing frequency', 0.0, 8.0, unit='Hz', read_only=False),
    ParamSpec('phase_lag', 0.3 * math.pi, 'lag of each joint behind the previous one',
              0.0, math.pi, unit='rad', read_only=False),
    ParamSpec('amplitudes', [0.26, 0.26, 0.12], 'swing amplitude per joint', unit='rad',
              read_only=False),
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
    ParamSpec('estimate_delay', 0.05,
              'swing estimates are used this long after their stamp, in stamp order, so the '
              'result does not depend on when DDS delivers them', 0.0, 1.0, unit='s'),
    ParamSpec('correction_prior_env', 'water',
              'swing corrector: the environment its identified prior is for (the joints carry '
              'the fluid load in water, none in air on the pivot)', choices=ENVIRONMENTS),
    ParamSpec('heading_mode', 'off',
              'off, heading (hold heading_target) or yaw_rate (hold yaw_rate_target): the '
              'head gyro closes the loop by biasing every zero offset',
              choices=('off', 'heading', 'yaw_rate')),
    ParamSpec('heading_target', 0.0,
              'heading to hold, relative to the heading at the start (the gyro gives no '
              'absolute heading)', -math.pi, math.pi, unit='rad', read_only=False),
    ParamSpec('yaw_rate_target', 0.0, 'yaw rate to hold', -2.0, 2.0, unit='rad/s',
              read_only=False),
    ParamSpec('turn_sign', HeadingControllerConfig.turn_sign,
              'sign of the yaw rate a positive common offset bias produces', -1.0, 1.0),
))
