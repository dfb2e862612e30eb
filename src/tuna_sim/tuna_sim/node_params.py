"""Parameters of the simulator node (tuna_sim.sim_node) as data, ROS-free.

The node declares them from here (tuna_common.params.declare_spec); the launcher's check
(tuna_bringup.config.validate) refuses, from the same specs and :func:`problems`, every value
the node would refuse.
"""

from typing import Any, Dict, List

from tuna_common import constants as c, names
from tuna_common.spec import ParamSpec, table

from .params import BodyParams, COMMAND_DELAY_S, FIN_JOINTS

_BODY = BodyParams()

SIM = table((
    ParamSpec('n_joints', names.N_JOINTS_DEFAULT, 'number of joints', names.N_JOINTS_DEFAULT,
              names.N_JOINTS_DEFAULT),
    ParamSpec('joints', 'em', 'em: coil-driven joints; ideal: joints follow the CPG',
              choices=('em', 'ideal')),
    ParamSpec('env', 'water', 'water, or air-pivot (in air on a pivot at the CG)',
              choices=('water', 'air-pivot')),
    ParamSpec('bus_voltage', c.BUS_VOLTAGE_V, 'H-bridge supply voltage', *c.BUS_VOLTAGE_RANGE_V,
              unit='V'),
    ParamSpec('timing', 'lockstep', 'lockstep or realtime', choices=('lockstep', 'realtime')),
    ParamSpec('control_rate', c.CONTROL_RATE_HZ, 'rate of steps, states and /clock',
              *c.CONTROL_RATE_RANGE_HZ, unit='Hz'),
    ParamSpec('dt', 0.001, 'integration step', 1e-5, 0.01, unit='s'),
    ParamSpec('duration', 0.0, 'simulated time after which the simulator stops; 0: never',
              0.0, 1e6, unit='s'),
    ParamSpec('seed', 0, 'seed of the sensor noise', 0, 2 ** 31 - 1),
    ParamSpec('autostart', True, 'start at once (else wait for the sim/start service)'),
    ParamSpec('fin_joint', _BODY.fin_joint,
              'caudal fin: rigid on the last link, or passive on a spring-damper joint',
              choices=FIN_JOINTS),
    ParamSpec('fin_stiffness', _BODY.fin_stiffness, 'passive fin joint torsional stiffness',
              0.0, 100.0, unit='N m/rad'),
    ParamSpec('fin_damping', _BODY.fin_damping, 'passive fin joint viscous damping',
              0.0, 1.0, unit='N m s/rad'),
    ParamSpec('frame_prefix', '', "prefix of the frame ids ('' or e.g. 'fish2/')"),
    ParamSpec('command_delay', COMMAND_DELAY_S,
              'latency from the joint sample to the coil command taking effect', 0.0, 0.1,
              unit='s'),
))


def problems(values: Dict[str, Any]) -> List[str]:
    """What the node refuses beyond each parameter's own range: the control period must be
    a whole number of steps, the command delay a whole number of steps within one period,
    the frame prefix '' or 'name/'."""
    out: List[str] = []
    prefix = values.get('frame_prefix', '')
    if isinstance(prefix, str) and names.frame_prefix_problem(prefix):
        out.append(names.frame_prefix_problem(prefix))
    rate = values.get('control_rate', SIM['control_rate'].default)
    dt = values.get('dt', SIM['dt'].default)
    delay = values.get('command_delay', SIM['command_delay'].default)
    if SIM['control_rate'].problem(rate) or SIM['dt'].problem(dt):
        return out
    period_ns = int(round(1e9 / rate))
    steps = period_ns * 1e-9 / dt
    if abs(steps - round(steps)) > 1e-6:
        out.append('dt must divide the control period 1/control_rate')
    if not SIM['command_delay'].problem(delay):
        delay_steps = delay / dt
        if abs(delay_steps - round(delay_steps)) > 1e-6 or delay > period_ns * 1e-9:
            out.append('command_delay must be a multiple of dt within one control period')
    return out
